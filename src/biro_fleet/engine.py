"""The Dask layer of `biro fleet`: find the rides, skip what the cache has, one task per ride, progress.

- Cluster: `distributed.LocalCluster` (N worker processes, one thread each, on 127.0.0.1, no
  dashboard) by default, or an existing scheduler (`--scheduler tcp://HOST:8786`).
- Tasks are sized per ride: the worker opens the ride itself (`ride_task.analyse_ride`), holds one
  at a time (one thread per worker) and returns a small row; the client keeps rows, never rides.
  Per car, one more task fits the car jointly over its current rides (at most `JOINT_RIDES`).
- A failed ride gets its reason in `error`; a worker lost mid-task is Dask's to handle (its tasks
  are rerun on another worker); each ride's row is kept once, by path.
- Cache: OUT_DIR/cache/<sha256 of the ride's bytes>.json, written as each row arrives, so a re-run
  (or a run after a crash) computes only new or changed rides. A row of another analysis version
  or profile is recomputed. Failed rides are cached too when the ride itself was at fault
  (unusable input); an internal error or a lost task is tried again next time.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from biro_core.errors import BiroInputError, printable
from biro_core.readers import find_reader
from biro_fleet.ride_task import ANALYSIS_VERSION, analyse_ride, content_hash, empty_row

JOINT_RIDES = 12
SKIP_NAMES = {"truth.json", "metadata.yaml"}


@dataclass
class RunStats:
    rides: int = 0
    computed: int = 0
    cached: int = 0
    failed: int = 0
    seconds: float = 0.0
    workers: int = 0
    not_rides: list[str] = field(default_factory=list)

    @property
    def rides_per_s(self) -> float:
        return self.computed / self.seconds if self.seconds > 0 else 0.0

    def line(self) -> str:
        return (f"{self.rides} rides: {self.computed} computed, {self.cached} skipped (done and unchanged), "
                f"{self.failed} failed; {self.workers} workers, {self.seconds:.1f} s "
                f"({self.rides_per_s:.2f} rides/s computed)")


def find_rides(dirs: Iterable[str | Path]) -> tuple[list[Path], list[Path]]:
    """Every ride under the folders (a rosbag2 folder counts as one ride), and the files no reader claims."""
    rides: list[Path] = []
    other: list[Path] = []
    for d in dirs:
        root = Path(d)
        if not root.exists():
            raise BiroInputError(f"{printable(root, 200)}: no such folder")
        if root.is_file():
            rides.append(root)
            continue
        for folder, subdirs, files in os.walk(root):
            here = Path(folder)
            if (here / "metadata.yaml").is_file():
                rides.append(here)  # a bag: one ride, not its parts
                subdirs.clear()
                continue
            subdirs[:] = sorted(s for s in subdirs if not s.startswith("."))
            for name in sorted(files):
                p = here / name
                if name.startswith(".") or name in SKIP_NAMES:
                    continue
                (rides if find_reader(p) is not None else other).append(p)
    return sorted(dict.fromkeys(rides)), other


class Cache:
    """Rows by content hash under OUT_DIR/cache (one small JSON file each: safe to write as rows arrive)."""

    def __init__(self, out_dir: Path, profile: str | None) -> None:
        self.folder = out_dir / "cache"
        self.folder.mkdir(parents=True, exist_ok=True)
        self.key = {"analysis_version": ANALYSIS_VERSION, "profile_option": profile}

    def get(self, digest: str) -> dict[str, Any] | None:
        path = self.folder / f"{digest}.json"
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return data.get("row") if data.get("key") == self.key else None

    def put(self, row: dict[str, Any]) -> None:
        if not row.get("content_hash") or row.get("internal_error") or row.get("lost"):
            return
        path = self.folder / f"{row['content_hash']}.json"
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"key": self.key, "row": row}, allow_nan=True), encoding="utf-8")
        tmp.replace(path)


def open_client(scheduler: str | None, workers: int):
    """A Dask client: to `scheduler`, or to a new local cluster of `workers` processes (closed with the client)."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise BiroInputError(f"--scheduler {printable(scheduler, 200)}: cannot connect ({exc})") from None
    if workers < 1:
        raise BiroInputError(f"--workers {workers}: needs at least 1")
    # localhost only; no dashboard, and the scheduler's health endpoint on a free port (not 8787 for all)
    cluster = LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"}, silence_logs=40,
        memory_limit="2GiB",
    )
    client = Client(cluster)
    client._biro_cluster = cluster  # closed with the client
    return client


def close_client(client) -> None:
    cluster = getattr(client, "_biro_cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


class Progress:
    """A one-line progress bar on stderr (rewritten in place on a terminal, every 10 % otherwise)."""

    def __init__(self, total: int, stream=None, enabled: bool = True) -> None:
        self.total, self.done, self.stream, self.enabled = total, 0, stream or sys.stderr, enabled
        self.t0 = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_decile = -1

    def step(self, n: int = 1) -> None:
        self.done += n
        if not self.enabled or not self.total:
            return
        frac = self.done / self.total
        rate = self.done / max(time.perf_counter() - self.t0, 1e-9)
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        text = f"[{bar}] {self.done}/{self.total} rides, {rate:.1f}/s"
        if self.tty:
            print("\r" + text, end="" if self.done < self.total else "\n", file=self.stream, flush=True)
        elif int(10 * frac) != self._last_decile:
            self._last_decile = int(10 * frac)
            print(text, file=self.stream, flush=True)


def analyse_rides(
    client, paths: list[Path], out_dir: Path, profile: str | None = None, progress: bool = True,
    on_result: Callable[[int, Any], None] | None = None,
) -> tuple[list[dict[str, Any]], RunStats]:
    """Rows of every ride (cached or computed on the cluster) in the order of `paths`."""
    from distributed import as_completed

    stats = RunStats(rides=len(paths), workers=len(client.scheduler_info().get("workers", {})))
    cache = Cache(out_dir, profile)
    rows: dict[str, dict[str, Any]] = {}
    todo: list[tuple[Path, str]] = []
    for p in paths:
        try:
            digest = content_hash(p)
        except OSError as exc:
            rows[str(p)] = empty_row(p, None, printable(f"{p}: cannot read ({exc.strerror or exc})", 400))
            continue
        hit = cache.get(digest)
        if hit is not None:
            hit["path"] = str(p)
            rows[str(p)] = hit
            stats.cached += 1
        else:
            todo.append((p, digest))
    t0 = time.perf_counter()
    bar = Progress(len(todo), enabled=progress)
    if todo:
        futures = {
            client.submit(analyse_ride, str(p), profile, digest, key=f"ride-{digest[:20]}-{i}", pure=False): p
            for i, (p, digest) in enumerate(todo)
        }
        for fut in as_completed(list(futures)):
            path = futures.pop(fut)
            if fut.status == "finished":
                row = fut.result()
            else:  # the task itself died (e.g. its workers kept being lost): say so, try again next run
                exc = fut.exception()
                row = empty_row(path, None, printable(f"task failed: {type(exc).__name__}: {exc}", 400))
                row["lost"] = True
            fut.release()
            if str(path) in rows:  # a rerun after a lost worker: the ride is kept once
                continue
            rows[str(path)] = row
            stats.computed += 1
            cache.put(row)
            bar.step()
            if on_result is not None:
                on_result(stats.computed, client)
    stats.seconds = time.perf_counter() - t0
    out = [rows[str(p)] for p in paths]
    stats.failed = sum(1 for r in out if r.get("error"))
    return out, stats


def fit_car(paths: list[str], profile: str | None = None) -> dict[str, Any]:
    """Joint fit of one car over its current rides (one parameter set for all): C_r, aux power, copper loss."""
    from biro_core.fit import fit_profile
    from biro_core.model import Model
    from biro_core.profile import load_profile
    from biro_core.readers import load_ride
    from biro_core.ride import prepare_ride

    rides, prof = [], None
    for p in paths:
        try:
            tel = load_ride(p)
            prof = prof or load_profile(profile or tel.vehicle or "biro")
            rides.append((Path(p).name, prepare_ride(tel, prof)))
        except BiroInputError:
            continue
    if not rides:
        return {"rides": 0}
    model = Model(prof)
    model = model if model.has("aux_load") else model.with_effect("aux_load", {"power_w": 0.0})
    free = [(e, p) for e, p in (("rolling", "c_r"), ("aux_load", "power_w"), ("motor_losses", "c2_w_per_nm2"))
            if model.has(e)]
    res = fit_profile(model, rides, free)
    out: dict[str, Any] = {"rides": len(rides)}
    for e, p in free:
        out[f"{e}.{p}"] = res.values[e][p]
    errs = [r.energy_error_pct_after for r in res.rides]
    out["energy_error_pct_median"] = float(sorted(errs)[len(errs) // 2])
    out["at_bound"] = ", ".join(res.at_bound) or None
    return out


def fit_cars(client, jobs: dict[str, list[str]], profile: str | None = None) -> dict[str, dict[str, Any]]:
    """The joint fit of every car on the cluster (one task per car); a car whose fit fails gets its error."""
    futures = {v: client.submit(fit_car, paths, profile, pure=False) for v, paths in jobs.items() if paths}
    out: dict[str, dict[str, Any]] = {}
    for v, fut in futures.items():
        try:
            out[v] = fut.result()
        except Exception as exc:  # noqa: BLE001 - one car's fit must not stop the report
            out[v] = {"error": printable(f"{type(exc).__name__}: {exc}", 300)}
    return out
