"""Exports: topics grouped by meaning under a prefix (two trials side by side), the source in
the metadata, Foxglove well-known schemas for the track and the warnings, layouts beside the
file, a CSV with absolute UTC time; all files or none."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from auvlog.errors import AuvlogError
from auvlog.ingest import ingest
from auvlog.ingest.export import euler_quaternion, export_table, topic_groups
from auvlog.ingest.mcap_reader import quaternion_angle
from auvlog.table import write_table
from auvlog_cli.app import app

START = "2024-06-01T10:00:00+00:00"


def _trial(path, shift: float = 0.0):
    t = np.arange(0.0, 2.0, 0.5)
    frame = pd.DataFrame({"t": t, "u": 1.0 + shift + 0 * t, "x": t, "y": 2 * t, "z": 3 + 0 * t,
                          "psi": 0.1 * t, "u_d": 1.0 + 0 * t})
    return write_table(frame, path, metadata={
        "start_time_utc": START, "source": f"lake/{path.stem}.csv",
        "quality": {"problems": ["1 gap longer than 1 s"], "gaps": [[0.5, 1.0]]}})


def _read(path):
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(c.topic, s.name, json.loads(m.data)) for s, c, m in reader.iter_messages()]
    return summary, msgs


def test_two_trials_with_prefixes_have_distinct_topics_and_their_sources(tmp_path):
    a = export_table(_trial(tmp_path / "a.parquet"), "mcap", tmp_path / "a.mcap",
                     topic_prefix="/trial1").out
    b = export_table(_trial(tmp_path / "b.parquet", 0.5), "mcap", tmp_path / "b.mcap",
                     topic_prefix="trial2").out
    (sa, ma), (sb, mb) = _read(a), _read(b)
    ta = {c.topic for c in sa.channels.values()}
    tb = {c.topic for c in sb.channels.values()}
    assert ta == {"/trial1/nav", "/trial1/setpoints", "/trial1/pose", "/trial1/tf", "/trial1/log"}
    assert tb == {t.replace("trial1", "trial2") for t in ta} and not ta & tb
    for c in sb.channels.values():
        assert c.metadata["source"] == "lake/b.csv" and c.metadata["producer"] == "ingest"
    schemas = {c.topic: sa.schemas[c.schema_id].name for c in sa.channels.values()}
    assert schemas["/trial1/pose"] == "foxglove.PoseInFrame"
    assert schemas["/trial1/tf"] == "foxglove.FrameTransform"
    assert schemas["/trial1/log"] == "foxglove.Log" and schemas["/trial1/nav"] == "auvlog.nav"
    pose = [m for topic, _, m in ma if topic == "/trial1/pose"]
    assert pose[2]["pose"]["position"] == {"x": 1.0, "y": 2.0, "z": 3.0}
    assert pose[2]["timestamp"] == {"sec": 1717236001, "nsec": 0} and pose[2]["frame_id"] == "ned"
    tf = [m for topic, _, m in mb if topic == "/trial2/tf"]
    assert tf[0]["child_frame_id"] == "trial2/base_link"
    logs = [m for topic, _, m in ma if topic == "/trial1/log"]
    assert [m["message"] for m in logs] == ["quality: 1 gap longer than 1 s", "gap 0.500 .. 1.000 s"]
    assert logs[1]["timestamp"] == {"sec": 1717236000, "nsec": 500_000_000}
    # the canonical topics still ingest without a mapping, whatever the prefix
    back = ingest(b).frame
    np.testing.assert_allclose(back["u"], 1.5)


def test_replay_columns_are_grouped_by_meaning():
    cols = ["t", "u", "loss_hat_1", "loss_smooth_std_2", "F_hat_3", "F_smooth_1", "d_hat_4",
            "b_M_smooth", "psi_hat", "n_smooth_2", "segment", "Q_m_used_1", "loss_true_1", "F_2",
            "lambda_hat_1"]
    assert topic_groups(cols, "/p") == {
        "/p/nav": ["u"], "/p/replay/loss": ["loss_hat_1", "loss_smooth_std_2"],
        "/p/replay/thrust": ["F_hat_3", "F_smooth_1"], "/p/replay/wrench": ["d_hat_4", "b_M_smooth"],
        "/p/replay/state": ["psi_hat", "n_smooth_2", "segment"], "/p/replay/motor": ["Q_m_used_1"],
        "/p/truth": ["loss_true_1", "F_2"], "/p/extra": ["lambda_hat_1"]}


def test_replay_export_names_its_producer_and_log(tmp_path):
    frame = pd.DataFrame({"t": [0.0, 0.1], "loss_hat_1": [1.0, 2.0]})
    src = write_table(frame, tmp_path / "est.parquet", units={"loss_hat_1": "N"},
                      metadata={"replay": {"log": "ft1.parquet", "warnings": ["short log"]}})
    summary, msgs = _read(export_table(src, "mcap", tmp_path / "est.mcap").out)
    chans = {c.topic: c for c in summary.channels.values()}
    assert chans["/auvlog/replay/loss"].metadata["producer"] == "replay"
    assert chans["/auvlog/replay/loss"].metadata["source"] == "ft1.parquet"
    assert ("/auvlog/log", "foxglove.Log") in {(t, s) for t, s, _ in msgs}


def test_layouts_reference_the_exported_series(tmp_path):
    res = export_table(_trial(tmp_path / "a.parquet"), "mcap", tmp_path / "a.mcap",
                       topic_prefix="/lake/day1")
    assert [p.name for p in res.layouts] == ["a.foxglove.json", "a.plotjuggler.xml"]
    fields = {t["topic"]: t["fields"] for t in res.topics}
    fox = json.loads(res.layouts[0].read_text())
    paths = [p["value"] for k, c in fox["configById"].items() if k.startswith("Plot!")
             for p in c["paths"]]
    assert "/lake/day1/nav.u" in paths and "/lake/day1/setpoints.u_d" in paths
    for p in paths:
        topic, field = p.rsplit(".", 1)
        assert field in fields[topic], p
    assert fox["configById"]["3D!auvlog"]["followTf"] == "lake/day1/base_link"
    assert fox["configById"]["RosOut!auvlog"]["topicToRender"] == "/lake/day1/log"
    curves = [c.get("name") for c in ET.fromstring(res.layouts[1].read_text()).iter("curve")]
    assert "/lake/day1/nav/u" in curves and "/lake/day1/setpoints/psi_d" not in curves
    csv = export_table(tmp_path / "a.parquet", "csv", tmp_path / "a.csv")
    assert [p.name for p in csv.layouts] == ["a.plotjuggler.xml"]
    curves = [c.get("name") for c in ET.fromstring(csv.layouts[0].read_text()).iter("curve")]
    assert curves == ["u[m/s]", "u_d[m/s]", "psi[rad]", "z[m]"]


def test_csv_has_absolute_utc_time(tmp_path):
    out = export_table(_trial(tmp_path / "a.parquet"), "csv", tmp_path / "a.csv",
                       layouts=False).out
    back = pd.read_csv(out)
    assert list(back.columns[:3]) == ["t[s]", "time_utc", "u[m/s]"]
    utc = pd.to_datetime(back["time_utc"])
    elapsed = (utc - pd.Timestamp(START)).dt.total_seconds()
    np.testing.assert_allclose(elapsed, back["t[s]"])
    assert back["time_utc"][1] == "2024-06-01T10:00:00.500000Z"
    assert not (tmp_path / "a.plotjuggler.xml").exists()


def test_bad_prefix_or_empty_table_writes_nothing(tmp_path):
    src = _trial(tmp_path / "a.parquet")
    with pytest.raises(AuvlogError, match="not a topic prefix"):
        export_table(src, "mcap", tmp_path / "x.mcap", topic_prefix="/a b")
    empty = write_table(pd.DataFrame({"t": [0.0]}), tmp_path / "e.parquet")
    res = CliRunner().invoke(app, ["export", str(empty), "--to", "mcap", "--out",
                                   str(tmp_path / "x.mcap")])
    assert res.exit_code == 2 and "no data to export" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet", "e.parquet"]


def test_quaternions_invert_to_the_euler_angles():
    rng = np.random.default_rng(4)
    phi, theta, psi = rng.uniform(-0.5, 0.5, 50), rng.uniform(-1.2, 1.2, 50), rng.uniform(-3, 3, 50)
    q = euler_quaternion(phi, theta, psi)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    for which, angle in (("roll", phi), ("pitch", theta), ("yaw", psi)):
        np.testing.assert_allclose(quaternion_angle(*q.T, which), angle, atol=1e-12)
