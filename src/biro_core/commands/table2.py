"""`biro table2`: ingest paper Table 2, report its inconsistencies, fit motor losses and R_i."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from biro_core.table2 import TABLE2_PATH, ingest_table2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", default=str(TABLE2_PATH), help="Table 2 as CSV (default: the bundled copy)")
    parser.add_argument("--json", metavar="OUT", help="write the fitted values and the disagreements as JSON")


def run(args: argparse.Namespace) -> int:
    res = ingest_table2(args.table)
    print(res.report())
    if args.json:
        Path(args.json).write_text(json.dumps({
            "motor_losses": {"c1_w_s_per_rad": res.c1, "c2_w_per_nm2": res.c2, "loss_rmse_w": res.loss_rmse_w},
            "battery_resistance": {"r_i_ohm": res.r_i_ohm, "v_oc_v": res.v_oc},
            "column_notes": res.column_notes,
            "disagreements": [
                {"row": d.row, "line": d.line, "column": d.column, "printed": d.printed, "expected": d.expected,
                 "note": d.note} for d in res.disagreements
            ],
        }, indent=2), encoding="utf-8")
    return 0
