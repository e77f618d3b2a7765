"""Measure the web app while it serves: achieved control rate and controller step time.

Starts the app in-process with the live Rerun stream, connects one headless Chromium tab to the page
(and, with --viewer, a second to the Rerun web viewer), records `--seconds` of every tick, and reads the
step times back from that recording. Prints one JSON object.

    python3 scripts/measure_serve.py --seconds 20 [--viewer] [--no-browser] [--controller proposed]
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
from tests.webapp_helpers import start_app  # noqa: E402


def step_times_us(path: Path) -> np.ndarray:
    """Every `timing/step_us` value in a recording."""
    values = []
    for chunk in rerun.chunk.RrdReader(str(path)).stream():
        if str(chunk.entity_path) == "/timing/step_us" and not chunk.is_static:
            batch = chunk.to_record_batch()
            column = next(n for n in batch.schema.names if n.endswith(":scalars"))
            values += [v for row in batch.column(column).to_pylist() for v in (row or [])]
    return np.asarray(values, dtype=float)


def measure(app, seconds: float) -> dict:
    time.sleep(2.0)  # settle (first ticks, first frames)
    before, started = app.loop.stats(), time.perf_counter()
    rates = []
    app.telemetry.start_recording()
    while time.perf_counter() - started < seconds:
        time.sleep(1.0)
        rates.append(app.loop.stats().rate_hz)
    after, wall = app.loop.stats(), time.perf_counter() - started
    path, _ = app.telemetry.stop_recording(app.options.recordings_dir)
    steps = step_times_us(path)
    return {
        "controller": app.loop.controller_name,
        "wall_s": round(wall, 2),
        "achieved_rate_hz": round((after.ticks - before.ticks) / wall, 1),
        "realtime_factor": round((after.ticks - before.ticks) / wall * app.loop.session.dt, 3),
        "per_second_rate_hz_min": min(rates),
        "dropped_ticks": after.dropped_ticks - before.dropped_ticks,
        "recorded_ticks": int(steps.size),
        "step_us": {"median": round(float(np.median(steps)), 1), "p99": round(float(np.percentile(steps, 99)), 1),
                    "max": round(float(steps.max()), 1)},
        "clients": len(app.server.get_clients()),
        "control_thread_priority_raised": app.loop.priority_raised,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--controller", default="proposed")
    parser.add_argument("--viewer", action="store_true", help="also open the Rerun web viewer in a tab")
    parser.add_argument("--no-browser", action="store_true", help="no browser at all")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        app = start_app(Path(tmp), rerun=True, controller=args.controller)
        try:
            if args.no_browser:
                result = measure(app, args.seconds)
            else:
                from playwright.sync_api import sync_playwright

                with sync_playwright() as pw:
                    context = pw.chromium.launch_persistent_context(
                        str(Path(tmp) / "profile"), executable_path=str(CHROMIUM), args=ARGS, headless=True,
                        viewport={"width": 1200, "height": 720})  # fmt: skip
                    open_page(context, app)
                    if args.viewer:
                        context.new_page().goto(app.rerun_url)
                    result = measure(app, args.seconds)
                    context.close()
        finally:
            app.stop()
    result.update(browser=not args.no_browser, rerun_viewer_tab=args.viewer)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
