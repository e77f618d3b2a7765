"""After a minute of serving: a Rerun viewer that connects late sees the live edge at once, and the
recording that ran all along cost no memory and holds every tick. (The suite's one long test, ~75 s.)"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from tests.webapp_helpers import free_port, rss_mb, rrd_times, start_app, wait_until

SERVE_S = 60.0  # before the viewer connects
CONNECT_S = 5.0  # the viewer must be at the live edge within this long
MAX_LAG_S = 1.0
RECORDING_RSS_MB = 20.0


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the headless viewer's --save file
def test_a_late_viewer_gets_the_live_edge_and_a_long_recording_costs_no_memory(tmp_path: Path) -> None:
    started = time.monotonic()
    # 15 MB of proxy history (it held the whole first minute of the live stream, more than the 30 s checked
    # below): with the default 25 MB the late viewer had more to take in and write out on a loaded CI host.
    app = start_app(tmp_path / "recordings", rerun=True, rerun_memory="15MB")
    received = tmp_path / "late-viewer.rrd"
    viewer = None
    try:
        recording_from = app.loop.clock
        app.panel.start_button.value = True
        time.sleep(5.0)  # warm-up: the first blocks, rerun's and viser's buffers
        rss_start = rss_mb()
        time.sleep(max(0.0, SERVE_S - (time.monotonic() - started)))
        rss_end = rss_mb()
        connected_at = app.loop.clock
        viewer = subprocess.Popen([sys.executable, "-m", "rerun_cli", "--headless", "--port", str(free_port()),
                                   "--save", str(received), app.rerun.grpc_url],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        time.sleep(CONNECT_S)
        clock = app.loop.clock  # also the last tick the recording must hold
        # It then writes out what it received (~15 MB: the proxy's history, newest first): 0.3 s here, but over 90 s
        # once on a loaded CI host. Cut short, its file ends mid-frame: what precedes the cut is what is checked.
        viewer.send_signal(signal.SIGINT)
        try:
            viewer.wait(30)
        except subprocess.TimeoutExpired:
            viewer.kill()
            viewer.wait(10)
        app.panel.stop_button.value = True
        recording = wait_until(lambda: sorted((tmp_path / "recordings").glob("*.rrd")), what="the recording")[0]
    finally:
        app.stop()
        if viewer is not None and viewer.poll() is None:
            viewer.kill()
    # The live edge: what the viewer got within CONNECT_S reaches the app's clock to within MAX_LAG_S, and
    # it came first (newest-first), not after the minute of history.
    mu = rrd_times(received, "/plots/mu", truncated_ok=True)
    assert mu.size and mu.max() >= clock - MAX_LAG_S, (mu.max() if mu.size else None, clock)
    assert mu[0] >= connected_at - MAX_LAG_S, (mu[0], connected_at)
    assert mu.min() < connected_at - 30  # history still followed
    # The recording: on disk as it went, so RSS stayed flat; every tick once.
    assert rss_end - rss_start < RECORDING_RSS_MB, (rss_start, rss_end)
    t = rrd_times(recording, "/plots/mu")
    assert t[0] < recording_from + 0.5 and t[-1] >= clock - 2e-3  # from start to stop (the loop's own clock)
    np.testing.assert_allclose(np.diff(t), 1e-3, atol=2e-9)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_a_file_cut_mid_frame_reads_up_to_the_cut(tmp_path: Path) -> None:
    """The late viewer's file, its writer killed, still yields what it received before (rerun's reader alone
    rejects the whole file)."""
    path = tmp_path / "streamed.rrd"
    rec = rr.RecordingStream("cut-file")
    rec.save(str(path))
    for block in range(20):  # 20 chunks of 50 rows, as the live stream sends them
        t = 1e-3 * np.arange(50 * block, 50 * (block + 1))
        rec.send_columns("plots/mu", indexes=[rr.TimeColumn("sim_time", duration=t)],
                         columns=rr.Scalars.columns(scalars=np.cos(t)))  # fmt: skip
    rec.flush()
    full = rrd_times(path, "/plots/mu")
    assert full.size == 1000
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2 + 1])
    with pytest.raises(RuntimeError):
        rrd_times(cut, "/plots/mu")
    head = rrd_times(cut, "/plots/mu", truncated_ok=True)
    assert 0 < head.size < full.size and np.array_equal(head, full[: head.size])
