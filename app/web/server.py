"""`passivity-cbf serve`: the control loop, the viser page and the live Rerun stream, started and stopped
together.

`App` owns the parts and their order: the Rerun subprocess first (it may refuse a busy port), then the
telemetry thread, the viser server and its page, the control loop and the render thread. `stop` undoes
it in reverse within ~2 s and saves an open recording under the recordings directory.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import viser

from controllers.jit import load_cached

from ..usage import DEFAULT_LIVE_EVERY, DEFAULT_RERUN_MEMORY, UsageError, check_memory_limit, check_positive, fail
from ..warmup import ensure_compiled
from ..world.robots import DEFAULT_ROBOT, RobotError, get_scenario, load_robot
from ..world.session import Session
from .live_loop import LiveLoop
from .live_telemetry import LiveTelemetry, RerunServer, live_recording
from .ui import ControlPanel


@dataclass(frozen=True)
class ServeOptions:
    """What `serve` needs; the CLI's `serve` options map one to one."""

    host: str = "127.0.0.1"
    port: int = 8080
    rerun_grpc_port: int = 9876
    rerun_web_port: int = 9090
    no_rerun: bool = False
    rerun_memory: str = DEFAULT_RERUN_MEMORY  # the proxy's history for late viewers
    scenario: str = "paper"
    robot: str = DEFAULT_ROBOT  # a name under assets/ or a robot folder (app/world/robots.py)
    controller: str = "proposed"
    compare: bool = False  # start in compare mode (the four controllers side by side)
    recordings_dir: Path = Path("recordings")
    control_rate: float = 1000.0
    integrator: str = "euler"  # how MuJoCo steps the plant (app/world/sim.py INTEGRATORS)
    live_every: int = DEFAULT_LIVE_EVERY  # live stream decimation (the recording keeps every tick)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ServeOptions:
        return cls(host=args.host, port=args.port, rerun_grpc_port=args.rerun_grpc_port,
                   rerun_web_port=args.rerun_web_port, no_rerun=args.no_rerun, rerun_memory=args.rerun_memory,
                   scenario=args.scenario, robot=args.robot,
                   controller=args.controller, compare=args.compare, recordings_dir=args.recordings_dir, control_rate=args.control_rate,
                   integrator=args.integrator, live_every=args.live_every)  # fmt: skip


class App:
    """The running web app. `start()`, then `stop()` (idempotent)."""

    def __init__(self, options: ServeOptions) -> None:
        self.options = options
        session = Session(get_scenario(options.scenario, options.robot), controller_name=options.controller,
                          control_rate=options.control_rate, integrator=options.integrator)  # fmt: skip
        self.loop = LiveLoop(session)
        self.rerun = None if options.no_rerun else RerunServer(options.host, options.rerun_grpc_port,
                                                                options.rerun_web_port, options.rerun_memory)  # fmt: skip
        self.server: viser.ViserServer | None = None
        self.panel: ControlPanel | None = None
        self.telemetry: LiveTelemetry | None = None
        self._stopped = False

    @property
    def url(self) -> str:
        """The page's URL (viser may have moved to another port than the one asked for)."""
        assert self.server is not None
        host = "127.0.0.1" if self.options.host in ("0.0.0.0", "::") else self.options.host
        return f"http://{host}:{self.server.get_port()}"

    @property
    def rerun_url(self) -> str | None:
        return self.rerun.viewer_url() if self.rerun is not None else None

    def start(self) -> None:
        live = None
        if self.rerun is not None:
            self.rerun.start()
            live = live_recording(self.rerun.grpc_url)
        self.telemetry = LiveTelemetry(self.loop.telemetry, live, live_every=self.options.live_every)
        self.telemetry.start()
        self.server = viser.ViserServer(host=self.options.host, port=self.options.port, verbose=False)
        self.panel = ControlPanel(self.server, self.loop, self.telemetry, self.options.recordings_dir,
                                  self.rerun_url)  # fmt: skip
        self.loop.notify(f"serving {self.options.scenario} with {self.loop.controller_name}")
        if self.options.compare:
            self.loop.set_compare(True)
        _quiet_garbage_collector()
        _return_large_buffers()
        load_cached()  # every kernel now: a rare path's first call (the soft fallback) would stall the loop ~0.1 s
        self.loop.start()
        self.panel.start()

    def stop(self) -> None:
        """Stop everything in reverse order; an open recording is saved first."""
        if self._stopped:
            return
        self._stopped = True
        self.loop.stop()
        if self.panel is not None:
            self.panel.stop()
            saved = self.panel.save_recording()
            if saved is not None:
                print(f"passivity-cbf: recording saved to {saved}", file=sys.stderr)
        if self.telemetry is not None:
            self.telemetry.stop()
            if self.telemetry.live is not None:
                self.telemetry.live.disconnect()
        if self.server is not None:
            self.server.stop()
        if self.rerun is not None:
            self.rerun.stop()


def _quiet_garbage_collector() -> None:
    """Fewer, cheaper garbage collections while serving: what is alive at start-up (modules, the model, the
    scene) moves to the permanent generation, and young collections run every 50,000 allocations instead of
    700. A tick allocates a few dozen short-lived objects and no reference cycles, so little is lost."""
    gc.freeze()
    gc.set_threshold(50_000, 20, 100)


def _return_large_buffers(threshold: int = 256 * 1024) -> bool:
    """Have glibc map every allocation of `threshold` bytes or more on its own, so that freeing it returns
    it to the system at once; False where there is no glibc.

    By default glibc raises that threshold to the size of the largest block freed so far (up to 32 MB), and
    later blocks below it come from heaps that keep their freed pages: sending a recording to a tab (the
    file serialised in several copies for a moment) then left ~3× its size in the RSS for good (measured:
    +67 MB after a 19 MB download; with this, back to where it was).
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    M_MMAP_THRESHOLD = -3
    return bool(libc.mallopt(M_MMAP_THRESHOLD, threshold))


def serve(args: argparse.Namespace) -> int:
    """Run the web app until Ctrl-C or SIGTERM, then exit the process (0); 1 if it could not start."""
    options = ServeOptions.from_args(args)
    for option, port in (("--port", options.port), ("--rerun-grpc-port", options.rerun_grpc_port),
                         ("--rerun-web-port", options.rerun_web_port)):  # fmt: skip
        if not 0 < port < 65536:
            raise fail(option, f"not a port: {port}")
    ports = [options.port] + ([] if options.no_rerun else [options.rerun_grpc_port, options.rerun_web_port])
    if len(set(ports)) < len(ports):
        raise UsageError(f"passivity-cbf: error: --port, --rerun-grpc-port and --rerun-web-port must differ, got {ports}")
    check_positive(("--control-rate", options.control_rate))
    try:
        load_robot(options.robot)
    except RobotError as err:
        raise fail("--robot", str(err)) from None
    try:
        check_memory_limit(options.rerun_memory)
    except ValueError as err:
        raise fail("--rerun-memory", str(err)) from None
    ensure_compiled(robot=options.robot)  # before the servers: a cold numba cache takes ~1.5 min, and says so
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    app = App(options)
    try:
        try:
            app.start()
        except RuntimeError as err:
            print(f"passivity-cbf: error: {err}", file=sys.stderr)
            return 1
        print(f"passivity-cbf: page at {app.url}", flush=True)
        if app.rerun_url:
            print(f"passivity-cbf: live plots at {app.rerun_url}", flush=True)
        while not stop.wait(0.2):
            pass
        started = time.perf_counter()
        print("passivity-cbf: stopping", file=sys.stderr, flush=True)
    finally:
        app.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(f"passivity-cbf: stopped in {time.perf_counter() - started:.2f} s", file=sys.stderr, flush=True)
    # Everything is saved, flushed and closed: skip the interpreter's teardown of viser's, numba's and MuJoCo's
    # modules, 0.5 s of a 0.6 s stop on a busy 2-core host (the stop above takes 0.03 s), the part load stretches.
    sys.stdout.flush()
    os._exit(0)
