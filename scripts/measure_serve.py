"""Measure the web app while it serves: control rate, controller step time and the server's memory.

Starts the app in-process with the live Rerun stream, connects one headless Chromium tab to the page
(and, with --viewer, a second to the Rerun web viewer), records `--seconds` of every tick from the page's
own Start/Stop recording buttons (the file comes back to the tab as a download), and reads the step
times back from that recording. Every `--rss-every` s it samples the process's resident memory (RSS);
growth is reported from the end of the warm-up (`--warm-up` s into the recording) and once more after the
recording was stopped and downloaded. Prints one JSON object.

    python3 scripts/measure_serve.py --seconds 20 [--viewer] [--no-browser] [--controller proposed]
    python3 scripts/measure_serve.py --compare --seconds 60     # compare mode: step times per arm
    python3 scripts/measure_serve.py --seconds 1800 --rss-every 10 --warm-up 60      # a soak
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rerun.chunk

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from tests.test_browser import ARGS, CHROMIUM, open_page  # noqa: E402
from app.telemetry import compare_prefix  # noqa: E402
from tests.webapp_helpers import rss_mb, start_app, wait_until  # noqa: E402


def step_times_us(path: Path, prefix: str = "") -> np.ndarray:
    """Every `timing/step_us` value in a recording (under `prefix`: compare mode's `compare/<controller>/`)."""
    values = []
    for chunk in rerun.chunk.RrdReader(str(path)).stream():
        if str(chunk.entity_path) == f"/{prefix}timing/step_us" and not chunk.is_static:
            batch = chunk.to_record_batch()
            column = next(n for n in batch.schema.names if n.endswith(":scalars"))
            values += [v for row in batch.column(column).to_pylist() for v in (row or [])]
    return np.asarray(values, dtype=float)


def measure(app, seconds: float, rss_every: float, warm_up: float, page=None) -> dict:
    """Record `seconds` of serving and sample RSS; `page` (a Playwright tab) stops the recording if given."""
    time.sleep(2.0)  # settle (first ticks, first frames)
    before, started = app.loop.stats(), time.perf_counter()
    rates, rss = [], []  # rss: (s since the recording started, MB)
    app.panel.start_button.value = True  # as the page's button does
    next_rss = 0.0
    while (elapsed := time.perf_counter() - started) < seconds:
        if elapsed >= next_rss:
            rss.append((round(elapsed, 1), round(rss_mb(), 1)))
            next_rss += rss_every
        time.sleep(min(1.0, seconds - elapsed))
        rates.append(app.loop.stats().rate_hz)
    after, wall = app.loop.stats(), time.perf_counter() - started
    rss_end = rss_mb()
    if page is not None:
        with page.expect_download(timeout=120_000) as download:
            page.get_by_role("button", name="Stop recording").click()
        download.value.path()  # wait until the browser has all of it
    else:
        app.panel.stop_button.value = True
    path = wait_until(lambda: not app.telemetry.recording and sorted(app.options.recordings_dir.glob("*.rrd")),
                      what="the recording to be saved")[-1]  # fmt: skip
    time.sleep(2.0)
    rss_after_stop = rss_mb()
    steps = step_times_us(path)
    warm = [mb for t, mb in rss if t >= warm_up] or [rss[-1][1]]
    arms = {arm.label: _distribution(step_times_us(path, compare_prefix(arm.label)))
            for arm in app.loop.arms if arm.label is not None}  # fmt: skip
    if arms:
        steps = step_times_us(path, compare_prefix(app.loop.controller_name))
    return {
        "controller": app.loop.controller_name,
        "compare": bool(arms),
        "arms_step_us": arms,
        "arms_resets": {arm.label: arm.resets for arm in app.loop.arms if arm.label is not None},
        "tick_us": {"median": round(after.tick_median_us, 1), "p99": round(after.tick_p99_us, 1)},
        "wall_s": round(wall, 2),
        "achieved_rate_hz": round((after.ticks - before.ticks) / wall, 1),
        "realtime_factor": round((after.ticks - before.ticks) / wall * app.loop.session.dt, 3),
        "per_second_rate_hz_min": min(rates),
        "dropped_ticks": after.dropped_ticks - before.dropped_ticks,
        "telemetry_dropped": after.telemetry_dropped,
        "recorded_ticks": int(steps.size),
        "recording_mb": round(path.stat().st_size / 1e6, 1),
        "step_us": _distribution(steps),
        "rss_mb": {"recording_start": rss[0][1], "after_warm_up": warm[0], "end": round(rss_end, 1),
                   "max_after_warm_up": max(warm + [round(rss_end, 1)]),
                   "growth_after_warm_up": round(rss_end - warm[0], 1),
                   "after_stop_and_download": round(rss_after_stop, 1), "samples": rss},
        "clients": len(app.server.get_clients()),
        "control_thread_priority_raised": app.loop.priority_raised,
    }  # fmt: skip


def _distribution(values: np.ndarray) -> dict[str, float]:
    return {"median": round(float(np.median(values)), 1), "p99": round(float(np.percentile(values, 99)), 1),
            "max": round(float(values.max()), 1), "count": int(values.size)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="length of the recording, s")
    parser.add_argument("--controller", default="proposed")
    parser.add_argument("--compare", action="store_true", help="serve in compare mode (the four controllers)")
    parser.add_argument("--control-rate", type=float, default=1000.0, help="the served control rate, Hz")
    parser.add_argument("--viewer", action="store_true", help="also open the Rerun web viewer in a tab")
    parser.add_argument("--no-browser", action="store_true", help="no browser at all")
    parser.add_argument("--rss-every", type=float, default=5.0, help="RSS sample period, s")
    parser.add_argument("--warm-up", type=float, default=10.0, help="s into the recording before RSS growth counts")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        app = start_app(Path(tmp) / "recordings", rerun=True, controller=args.controller, compare=args.compare,
                        control_rate=args.control_rate)  # fmt: skip
        try:
            if args.no_browser:
                result = measure(app, args.seconds, args.rss_every, args.warm_up)
            else:
                from playwright.sync_api import sync_playwright

                with sync_playwright() as pw:
                    context = pw.chromium.launch_persistent_context(
                        str(Path(tmp) / "profile"), executable_path=str(CHROMIUM), args=ARGS, headless=True,
                        viewport={"width": 1200, "height": 720}, accept_downloads=True)  # fmt: skip
                    page = open_page(context, app)
                    if args.viewer:
                        context.new_page().goto(app.rerun_url)
                    result = measure(app, args.seconds, args.rss_every, args.warm_up, page)
                    context.close()
        finally:
            app.stop()
    result.update(control_rate_hz=args.control_rate, browser=not args.no_browser, rerun_viewer_tab=args.viewer)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
