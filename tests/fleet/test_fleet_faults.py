"""Fault tests of `biro fleet`: a worker killed mid-run, a corrupt ride among good ones (through the command)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq

from biro_fleet.cli import analyse_fleet

BIRO = Path(sys.executable).with_name("biro")


def _some_rides(fleet: Path, dest: Path, cars: int, per_car: int) -> list[Path]:
    out = []
    for car in sorted(p for p in fleet.iterdir() if p.is_dir())[:cars]:
        for ride in sorted(car.glob("*.csv"))[:per_car]:
            target = dest / car.name / ride.name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(ride, target)
            out.append(target)
    return out


def test_worker_killed_mid_run_its_tasks_rerun_and_no_ride_counted_twice(small_fleet: Path, tmp_path: Path,
                                                                        fleet_client) -> None:
    rides = _some_rides(small_fleet, tmp_path / "rides", cars=2, per_car=3)
    killed: dict[str, object] = {}

    def kill_a_busy_worker(done: int, client) -> None:
        if killed:
            return
        busy = {addr: keys for addr, keys in client.processing().items() if keys}
        if not busy:
            return
        addr, keys = next(iter(busy.items()))
        pid = client.run(os.getpid, workers=[addr])[addr]
        killed.update(pid=pid, keys=set(keys), after=done)
        os.kill(pid, signal.SIGKILL)  # the worker process dies mid-task (its nanny starts a new one)

    fleet_client.wait_for_workers(2, timeout=120)
    try:
        res = analyse_fleet([tmp_path / "rides"], tmp_path / "out", client=fleet_client, progress=False,
                            on_result=kill_a_busy_worker)
    finally:
        fleet_client.wait_for_workers(2, timeout=120)  # the nanny has started a new worker for the others
    assert killed, "no worker was busy to kill"
    assert res.stats.computed == len(rides) and res.stats.failed == 0
    ids = [r["ride_id"] for r in res.rows]
    assert sorted(ids) == sorted({*ids}) and len(ids) == len(rides)  # each ride once
    table = pq.read_table(tmp_path / "out" / "rides.parquet")
    assert table.num_rows == len(rides) and table.column("error").null_count == len(rides)
    # the rides that were on the killed worker were computed again by another worker
    rerun = [r for r in res.rows if any(k.startswith(f"ride-{r['content_hash'][:20]}") for k in killed["keys"])]
    assert rerun and all(not r["worker"].endswith(f":{killed['pid']}") for r in rerun)


def test_corrupt_ride_is_listed_with_its_error_and_the_rest_finish(small_fleet: Path, tmp_path: Path,
                                                                   fleet_client) -> None:
    rides_dir = tmp_path / "rides"
    good = _some_rides(small_fleet, rides_dir, cars=1, per_car=2)
    car = good[0].parent
    (car / "garbage.csv").write_bytes(os.urandom(4000).replace(b"\n", b"\x00"))
    head = good[0].read_text().splitlines()
    n_meta = sum(1 for line in head if line.startswith("#"))
    (car / "header-only.csv").write_text("\n".join(head[: n_meta + 1]) + "\n")
    (rides_dir / "notes.json").write_text("{}")  # not a ride: ignored, said on stderr
    env = {**os.environ, "BIRO_DEBUG": ""}
    res = subprocess.run([str(BIRO), "fleet", str(rides_dir), "--out", str(tmp_path / "out"), "--workers", "1",
                          "--no-progress"], capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "4 rides: 4 computed, 0 skipped" in res.stdout and "2 failed" in res.stdout
    table = pq.read_table(tmp_path / "out" / "rides.parquet").to_pylist()
    by = {Path(r["path"]).name: r for r in table}
    assert by["garbage.csv"]["error"] and "garbage.csv" in by["garbage.csv"]["error"]
    assert by["header-only.csv"]["error"]
    for g in good:
        assert by[g.name]["error"] is None and by[g.name]["energy_wh"] > 0
    assert "failed: " in res.stderr and "garbage.csv" in res.stderr
    html = (tmp_path / "out" / "report.html").read_text()
    assert "id='failed-table'" in html and "garbage.csv" in html
    # unchanged corrupt rides are not tried again either (the same cache, read in-process)
    again = analyse_fleet([rides_dir], tmp_path / "out", client=fleet_client, progress=False)
    assert (again.stats.computed, again.stats.cached, again.stats.failed) == (0, 4, 2)
