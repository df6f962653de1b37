"""Where the recorder's memory grows: the RecorderNode in this process (tracemalloc on), the rest of
the graph replaying a ride at --rate through `biro launch` (no --record: this is the recorder)."""

from __future__ import annotations

import argparse
import ctypes
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class _MI(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                "fsmblks", "uordblks", "fordblks", "keepcost")]


_libc = ctypes.CDLL("libc.so.6")
_libc.mallinfo2.restype = _MI


def mi() -> str:
    m = _libc.mallinfo2()
    return (f"heap {m.arena / 1e6:6.2f} used {m.uordblks / 1e6:6.2f} free {m.fordblks / 1e6:6.2f} "
            f"mmap {m.hblkhd / 1e6:6.2f}")


def rss_mb() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ride", type=float, default=1200.0)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--trace", action="store_true")
    ap.add_argument("--depth", type=int, default=5000)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "tests"))
    sys.path.insert(0, str(ROOT / "bench"))
    import conftest  # noqa: F401
    import fault_table
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from biro_bringup.recorder import RecorderNode

    tmp = Path(tempfile.mkdtemp(prefix="h3-recmem-"))
    log = fault_table.make_ride_log(tmp, args.ride)
    rclpy.init()
    if args.trace:
        tracemalloc.start(12)
    node = RecorderNode(parameter_overrides=[Parameter("output_dir", value=str(tmp / "rides")),
                                             Parameter("queue_depth", value=args.depth)])
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    proc = subprocess.Popen([sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(log), "--rate",
                             str(args.rate)], stdout=open(tmp / f"launch_{args.depth}.out", "w"),
                            stderr=subprocess.STDOUT)
    wall = args.ride / args.rate
    t_first = None
    snap0 = None
    rss0 = None
    samples = []
    try:
        while proc.poll() is None:
            ex.spin_once(timeout_sec=0.05)
            n = sum(node.rec.counts.values())
            if t_first is None and n:
                t_first = time.monotonic()
            if t_first is None:
                continue
            el = time.monotonic() - t_first
            if not samples or el - samples[-1][0] >= 5.0:
                samples.append((el, rss_mb(), n))
                print(f"{el:6.1f} s  RSS {rss_mb():7.2f} MB  messages {n}  {mi()}", flush=True)
            if snap0 is None and el >= 0.2 * wall:
                rss0 = rss_mb()
                if args.trace:
                    snap0 = tracemalloc.take_snapshot()
                else:
                    snap0 = True
            if el >= wall:
                break
        rss1 = rss_mb()
        print(f"depth {args.depth}: heap {mi()}; received {dict(sorted(node.rec.received.items()))}")
        print(f"RSS growth over the last 80 %: {rss1 - rss0:.2f} MB -> {(rss1 - rss0) / (0.8 * args.ride / 3600):.2f} "
              f"MB per ride hour at {args.rate:g}x")
        if args.trace:
            snap1 = tracemalloc.take_snapshot()
            cur, peak = tracemalloc.get_traced_memory()
            print(f"traced now {cur / 1e6:.2f} MB peak {peak / 1e6:.2f} MB")
            for st in snap1.compare_to(snap0, "traceback")[:8]:
                print(st)
                for line in st.traceback.format()[-12:]:
                    print("    ", line)
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=30)
        node.close()
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
