"""docs/foxglove/spin_att.json names only topics, fields and frames that an output bag has.

(The layout itself is drawn by Foxglove Studio, which these tests do not run; see
docs/validation/foxglove.md for the check with Foxglove's own readers.)"""
from __future__ import annotations

import json
import re
from pathlib import Path

from spin_att_nodes.io.bag import BagReader

LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "spin_att.json"


def test_layout_topics_fields_and_frames_exist(processed_small: Path) -> None:
    layout = json.loads(LAYOUT.read_text())
    config = layout["configById"]
    with BagReader(processed_small) as reader:
        topics = reader.topics
        last = {t: m for t, _, _, m in reader.messages()}  # one message per topic
        frames = {"eci"} | {tf.child_frame_id for t in ("/tf", "/tf_static") for _, _, _, m in reader.messages([t])
                            for tf in m.transforms}
    script = layout["userNodes"]["attitude-error"]["sourceCode"]
    inputs = json.loads(re.search(r"export const inputs = (\[.*?\]);", script).group(1))
    assert set(inputs) <= set(topics)
    for panel, cfg in config.items():
        for path in cfg.get("paths", []):
            topic, *fields = re.sub(r"\{[^}]*\}", "", path["value"]).split(".")
            if topic.startswith("/studio_script/"):
                assert fields == ["error_deg"] and "error_deg" in script
                continue
            obj = last[topic]
            for name in fields:
                obj = getattr(obj, name)
            assert isinstance(obj, float), (panel, path["value"])
    three_d = config["3D!eci"]
    assert three_d["followTf"] == "eci"
    shown = {k.removeprefix("frame:") for k, v in three_d["transforms"].items() if v["visible"]}
    assert {"body", "body_truth", "body_mag_hci", "antenna_A", "antenna_B", "hci"} <= shown
    assert shown - {"body_joint"} <= frames  # body_joint: only with --stages ...,attitude_joint
