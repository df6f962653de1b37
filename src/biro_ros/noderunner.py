"""Run one rclpy node as a process with shutdown that works every time.

rclpy's default signal handling fails about one SIGINT in four when several nodes start together
(`RCLError: context is invalid`, see ros2-from-pip.md). Here the process owns SIGINT/SIGTERM: a
handler only sets a flag, the loop spins with a short timeout, and the node is destroyed before
the context is shut down.

The executor is rclpy's EventsExecutor (rclpy.experimental): measured here with 13
subscriptions, SingleThreadedExecutor.spin_once costs ~640 us per message and cannot keep up with
a 20x replay (~2700 msg/s); the EventsExecutor takes ~5 us. Set BIRO_EXECUTOR=single to fall back.

Used by every `biro_*/node.py`:

    def main(argv: list[str] | None = None) -> int:
        return run_node(MyNode, argv)

A ValueError or rclpy ParameterException while constructing the node (a bad parameter) is printed
as one line and the process exits 2; the launcher does not restart a node that exits 2.

Startup is safe against a signal at any moment. Python turns a SIGINT into KeyboardInterrupt
from its first instruction on, so a SIGINT during the ~0.5 s of imports before `run_node` used to
end in a traceback. A spawner (the launcher) therefore starts nodes with SIGINT and SIGTERM
blocked (`block_stop_signals` as preexec_fn; the mask survives exec): a signal that arrives early
stays pending, and `run_node` unblocks them only once its own handler is installed, so the
pending signal is then taken as a clean stop (exit 0, before or after the node is built).

Warm standby (issue 13: a killed node back within 3 s). Most of a node's start-up is Python imports
(rclpy, numpy, scipy, its own modules: ~2 s of CPU for the dynamics and elevation nodes, 5-15 s of
wall time on a loaded 2-core machine), not its ROS set-up. A process started with BIRO_STANDBY=1
therefore stops before `rclpy.init`: it imports what a node of its kind had loaded once built (the
list a running node writes to BIRO_PRELOAD_FILE), then waits for one line on stdin. "go" makes it
the node (rclpy.init, the node, spinning: ~0.1 s of CPU); end of file or SIGINT/SIGTERM ends it
(exit 0) without it ever joining the ROS graph. The launcher keeps one per node and hands over to
it when the node dies.

A node ends the process itself (e.g. the CAN bridge at the end of a replayed log) by setting
`node.finished = True` and optionally `node.exit_code`; `node.close()`, when defined, runs before
the node is destroyed (the recorder closes its bag there).
"""

from __future__ import annotations

import importlib
import inspect
import math
import os
import select
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

MAX_CONSECUTIVE_ERRORS = 50
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
STANDBY_ENV = "BIRO_STANDBY"  # "1": a warm standby, waits for "go" on stdin before it builds the node
PRELOAD_ENV = "BIRO_PRELOAD_FILE"  # the modules a node of this kind has loaded (written by it, read by its standby)
PRELOAD_LATE_S = 10.0  # the list is written again after this long (modules imported at the first samples)


def block_stop_signals() -> None:
    """preexec_fn for a node's process: SIGINT/SIGTERM wait (pending) until run_node handles them."""
    signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)


def run_node(
    node_factory: Callable[..., Any],
    args: Sequence[str] | None = None,
    *,
    context: Any = None,
    stop_event: threading.Event | None = None,
    spin_timeout_s: float = 0.1,
) -> int:
    """Create the node with `node_factory(context=ctx)` (or `()` if it takes no context), spin it
    until SIGINT/SIGTERM, `stop_event`, or `node.finished`; return the process exit code.

    `args` are the process arguments (sys.argv when None) including `--ros-args ...`. With a
    given `context` (in-process tests) rclpy is initialised on it and no signal handler is
    installed; stop it with `stop_event`.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    argv = list(sys.argv if args is None else args)
    stop = stop_event or threading.Event()
    own_context = context is None
    ctx = Context() if own_context else context
    previous: dict[int, Any] = {}
    if own_context and threading.current_thread() is threading.main_thread():
        def _on_signal(signum: int, _frame: Any) -> None:
            stop.set()

        for sig in STOP_SIGNALS:
            previous[sig] = signal.signal(sig, _on_signal)
        # A signal that came while the process was starting (blocked by the spawner) lands now,
        # in _on_signal: a clean stop, not a KeyboardInterrupt.
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    if own_context and os.environ.get(STANDBY_ENV) == "1":
        if not wait_as_standby(stop):
            return 0  # not needed (the launcher closed the pipe) or stopped: never joined the graph
        os.environ.pop(STANDBY_ENV, None)
    rclpy.init(args=argv, context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    code = 0
    try:
        if stop.is_set():  # stopped before the node existed: nothing to build or to close
            return 0
        try:
            node = node_factory(context=ctx) if _takes_context(node_factory) else node_factory()
        except (ValueError, ParameterException) as exc:  # a bad parameter: one line, exit 2
            name = getattr(node_factory, "__name__", "node")
            print(f"{name}: bad configuration: {exc}", file=sys.stderr, flush=True)
            return 2
        executor = make_executor(ctx)
        executor.add_node(node)
        preload_file = os.environ.get(PRELOAD_ENV) if own_context else None
        if preload_file:
            write_preload_list(preload_file)
        late_list_at = time.monotonic() + PRELOAD_LATE_S if preload_file else math.inf
        errors = 0
        while not stop.is_set() and not getattr(node, "finished", False) and ctx.ok():
            if time.monotonic() >= late_list_at:
                late_list_at = math.inf
                write_preload_list(preload_file)
            try:
                executor.spin_once(timeout_sec=spin_timeout_s)
                errors = 0
            except (KeyboardInterrupt, ExternalShutdownException):
                break
            except Exception:  # a callback raised: report it, keep the node alive
                errors += 1
                _log(node, f"callback error ({errors} in a row):\n{traceback.format_exc()}")
                if errors >= MAX_CONSECUTIVE_ERRORS:
                    _log(node, f"{errors} callback errors in a row: giving up")
                    code = 1
                    break
                time.sleep(0.01)
        code = code or int(getattr(node, "exit_code", 0) or 0)
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                try:
                    close()
                except Exception:
                    _log(node, f"close() failed:\n{traceback.format_exc()}")
            if executor is not None:
                executor.remove_node(node)
            node.destroy_node()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if ctx.ok():
            ctx.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code


def wait_as_standby(stop: threading.Event, poll_s: float = 0.25) -> bool:
    """A warm standby's wait: preload the modules listed in $BIRO_PRELOAD_FILE (again whenever the
    list changes), until stdin says "go" (True) or ends, or a stop signal comes (False).

    Stdin is looked at between two modules too: a standby told to go while still preloading (its
    node killed again soon after the last hand-over, before this standby was ready) stops preloading
    and becomes the node at once; the node's own imports then load what it needs, and only that,
    instead of the whole list first."""
    path = os.environ.get(PRELOAD_ENV, "")
    seen_mtime = None
    fd = sys.stdin.fileno()
    said: list[bytes] = []  # what stdin said (empty: nothing yet)

    def spoke(timeout_s: float = 0.0) -> bool:
        if not said:
            try:
                ready, _, _ = select.select([fd], [], [], timeout_s)
            except (OSError, ValueError):  # no usable stdin: nobody can wake this standby
                said.append(b"")
                return True
            if ready:
                said.append(os.read(fd, 64))
        return bool(said)

    while not stop.is_set():
        try:
            mtime = os.stat(path).st_mtime_ns if path else None
        except OSError:
            mtime = None
        if mtime is not None and mtime != seen_mtime:
            seen_mtime = mtime
            preload(path, stop, until=spoke)
        if spoke(poll_s):
            return said[0].startswith(b"go")
    return False


def preload(path: str, stop: threading.Event | None = None, until: Callable[[], bool] | None = None) -> int:
    """Import every module named in the file that is not loaded yet (one that fails is skipped:
    it fails again, with its real error, when the node imports it), until `stop` is set or `until()`
    says so (looked at between modules); returns how many were imported."""
    try:
        with open(path, encoding="utf-8") as f:
            names = f.read().split()
    except OSError:
        return 0
    done = 0
    for name in names:
        if name in sys.modules or name.startswith("__"):
            continue
        if stop is not None and stop.is_set() or until is not None and until():
            break
        try:
            importlib.import_module(name)
            done += 1
        except Exception:  # noqa: BLE001 - a module that cannot be preloaded is simply not preloaded
            continue
    return done


def write_preload_list(path: str) -> None:
    """The modules this process has loaded, for its kind's next standby (atomic: a standby never
    reads half a list). A failure to write only costs the next standby its head start."""
    try:
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write("\n".join(n for n in list(sys.modules) if not n.startswith("__")) + "\n")
        os.replace(tmp, path)
    except OSError:
        pass


def make_executor(context: Any) -> Any:
    """EventsExecutor unless BIRO_EXECUTOR=single (or it is unavailable in this rclpy)."""
    import os

    from rclpy.executors import SingleThreadedExecutor

    if os.environ.get("BIRO_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor(context=context)
        except (ImportError, AttributeError):
            pass
    return SingleThreadedExecutor(context=context)


def _takes_context(factory: Callable[..., Any]) -> bool:
    """True when the factory accepts `context=` (a Node subclass passing **kwargs on does)."""
    try:
        params = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.name == "context" or p.kind is inspect.Parameter.VAR_KEYWORD for p in params)


def _log(node: Any, text: str) -> None:
    try:
        node.get_logger().error(text)
    except Exception:
        print(text, file=sys.stderr, flush=True)
