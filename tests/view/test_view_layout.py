"""The Foxglove layout in the repo shows only what the view forwards and the bags record, by field
names that exist in the messages (so it opens the live view and the recorded MCAP bags alike)."""

from __future__ import annotations

import json
import re
from pathlib import Path

LAYOUT = Path(__file__).resolve().parents[2] / "src" / "biro_bringup" / "config" / "foxglove-layout.json"


def _paths(node: object) -> list[str]:
    if isinstance(node, dict):
        return [v for k, v in node.items() if k == "value" and isinstance(v, str)] + \
            [p for v in node.values() for p in _paths(v)]
    if isinstance(node, list):
        return [p for v in node for p in _paths(v)]
    return []


def test_layout_paths_are_forwarded_topics_and_real_fields() -> None:
    from biro_bringup.bagio import typestore
    from biro_bringup.view import VIEW_TOPICS

    store = typestore()
    paths = _paths(json.loads(LAYOUT.read_text()))
    assert len(paths) >= 15
    topics = {("/" + t.lstrip("/")): m for t, m in VIEW_TOPICS.items()}
    shown = set()
    for path in paths:
        topic, field = re.match(r"(/[a-z_/]+?)\.(.*)", path).groups()
        assert topic in topics, path
        shown.add(topic)
        msgtype = topics[topic]
        for part in re.sub(r"\[:\]\{[^}]*\}", "", field).split("."):  # effects[:]{name=="aero"}.power_w
            fields = dict(store.fielddefs[msgtype][1])
            assert part in fields, f"{path}: no field {part!r} in {msgtype}"
            kind = fields[part]
            if kind[0] == 4:  # a sequence: its element type
                kind = kind[1][0]
            if kind[0] == 2:  # a message: descend
                msgtype = kind[1]
    assert {"/biro/energy", "/biro/advice", "/biro/range", "/biro/battery", "/biro/elevation"} <= shown
    assert 'effects[:]{name=="aero"}.power_w' in " ".join(paths)  # energy by effect, by name
