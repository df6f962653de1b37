"""Fleet analysis (`biro fleet`, contract §10): which car of a fleet has gone wrong, and since when.

Pure pieces, testable without Dask: `ride_task` (one ride: hash, diagnosis, the tracked parameters),
`history` (per-car change detection over those parameters, ranking against own history and the
fleet), `tables` (Parquet), `report` (HTML), `demo` (a synthetic fleet with planted faults). The
thin Dask layer is `engine` (cluster, tasks per ride, progress, content-hash cache); `cli` wires
the command. Nothing is imported here so that `biro --help` stays fast.
"""
