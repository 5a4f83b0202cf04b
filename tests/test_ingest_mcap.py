"""MCAP ingest and info: JSON multi-rate topics, ROS 2 CDR written by rosbags, files written by
other MCAP writers (C++ libmcap, Go), and export round trips."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import needs
from mcap.reader import make_reader
from mcap.writer import Writer
from test_ingest_csv import START, angle_err, fake_frame

from auvlog.errors import LogFormatError, MappingError
from auvlog.ingest import info, ingest, ingest_to_parquet
from auvlog.ingest.export import export_table
from auvlog.ingest.mapping import mapping_from_dict, mapping_from_text
from auvlog.synth_writers import write_multirate_mcap
from auvlog.table import read_table, write_table

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO.parent / "shared" / "data" / "real" / "rosbag2-mcap-fixtures"
T0_NS = 1_717_236_000_000_000_000


@pytest.fixture(scope="module")
def multirate(tmp_path_factory):
    d = tmp_path_factory.mktemp("mcap")
    truth = fake_frame(duration=40.0)
    path, map_path = write_multirate_mcap(truth, d / "f2.mcap", START)
    return truth, path, map_path


def test_multirate_json_mcap(multirate):
    truth, path, map_path = multirate
    res = ingest(path, map_path)
    f, q = res.frame, res.quality
    assert res.metadata["rate_hz"] == 20.0  # the fastest mapped topic
    assert q.streams["/nav/state"]["messages"] == 800
    assert q.streams["/thrusters/rpm"]["messages"] == 400
    assert q.problems == []
    ok = f["t"] > 0.1
    tr = truth.set_index(np.round(truth["t"], 6))
    ref = tr.reindex(np.round(f["t"][ok] / 0.02) * 0.02, method="nearest")
    # 20 Hz topics sample the truth; 10 Hz ones are interpolated in between
    assert np.nanmax(np.abs(f["u"][ok].to_numpy() - ref["u"].to_numpy())) < 2e-3
    assert np.nanmax(np.abs(f["n_1"][ok].to_numpy() - ref["n_1"].to_numpy())) < 0.02
    assert np.nanmax(angle_err(f["psi"][ok], ref["psi"])) < 0.01  # across +-pi, unwrapped
    # set-points come on change and are held: exactly the truth's two values
    assert set(np.round(f["u_d"][ok], 9)) == {1.0, 1.5}
    assert f["u_d"].notna().all() and res.start_time_utc.isoformat().startswith("2024-06-01")


def test_sample_file_reads_back_with_mcaps_own_reader(multirate):
    _, path, _ = multirate
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        counts = {summary.channels[c].topic: n
                  for c, n in summary.statistics.channel_message_counts.items()}
        first = next(reader.iter_messages(topics=["/thrusters/rpm"]))
    assert counts["/nav/state"] == 800 and counts["/control/wrench"] == 400
    assert len(json.loads(first[2].data)["data"]) == 4
    topics = {t["topic"]: t for t in info(path)["topics"]}
    assert topics["/nav/state"]["messages"] == 800
    assert topics["/nav/state"]["rate_hz"] == pytest.approx(20.0, rel=1e-3)


def _json_mcap(path: Path, topics: dict[str, list[tuple[float, dict]]]) -> Path:
    with path.open("wb") as fh:
        w = Writer(fh)
        w.start()
        ids = {t: w.register_channel(t, "json", w.register_schema(t, "jsonschema", b"{}"))
               for t in topics}
        msgs = sorted((ts, t, m) for t, lst in topics.items() for ts, m in lst)
        for ts, t, m in msgs:
            ns = T0_NS + round(ts * 1e9)
            w.add_message(ids[t], log_time=ns, publish_time=ns, data=json.dumps(m).encode())
        w.finish()
    return path


def test_unchunked_mcap_without_summary(tmp_path):
    path = tmp_path / "raw.mcap"
    with path.open("wb") as fh:
        w = Writer(fh, use_chunking=False, use_summary_offsets=False, use_statistics=False)
        w.start()
        cid = w.register_channel("/d", "json", w.register_schema("d", "jsonschema", b"{}"))
        for k in range(5):
            w.add_message(cid, log_time=T0_NS + k * 10**8, publish_time=0,
                          data=json.dumps({"depth": k}).encode())
        w.finish()
    f = ingest(path, mapping_from_dict({"channels": {"z": {"source": "/d:depth"}}})).frame
    np.testing.assert_allclose(f["z"], np.arange(5.0))
    assert info(path)["topics"][0]["messages"] == 5


def test_no_interpolation_across_gaps_and_angle_wrap(tmp_path):
    nav = [(k * 0.1, {"hdg": (350 + 4 * k) % 360, "u": k * 0.1}) for k in range(30)
           if not 10 < k < 21]  # a 1.1 s hole
    path = _json_mcap(tmp_path / "g.mcap", {"/nav": nav})
    m = mapping_from_dict({"resample": {"rate_hz": 20},
                           "channels": {"psi": {"source": "/nav:hdg", "unit": "deg"},
                                        "u": {"source": "/nav:u"}}})
    res = ingest(path, m)
    f = res.frame.set_index(np.round(res.frame["t"], 6))
    assert f.loc[0.25, "psi"] == pytest.approx(math.radians(0.0), abs=1e-9)  # 358 -> 2 deg
    assert f.loc[0.15, "psi"] == pytest.approx(math.radians(-4.0), abs=1e-9)
    assert f.loc[1.05:2.05, "u"].isna().all() and f.loc[2.1, "u"] == pytest.approx(2.1)
    assert f.loc[1.0, "u"] == pytest.approx(1.0)
    assert res.quality.gaps == [(pytest.approx(1.0), pytest.approx(2.1))]
    assert res.quality.gap_samples["u"] == 21


def _rosbag(tmp_path: Path) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    bag = tmp_path / "bag"

    def header(k):
        t = T0_NS + k * 50_000_000
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=t // 10**9, nanosec=t % 10**9), frame_id="base")

    def vec(x, y, z):
        return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        wrench = w.add_connection("/wrench", "geometry_msgs/msg/WrenchStamped", typestore=ts)
        arr = w.add_connection("/rpm", "std_msgs/msg/Float64MultiArray", typestore=ts)
        joints = w.add_connection("/joints", "sensor_msgs/msg/JointState", typestore=ts)
        for k in range(40):
            yaw = 0.05 * k
            q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                  w=math.cos(yaw / 2))
            pose = T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=float(k), y=0.0, z=-2.0),
                    orientation=q),
                covariance=np.zeros(36))
            twist = T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=vec(0.5 + 0.01 * k, 0, 0),
                                                   angular=vec(0, 0, 0.1)),
                covariance=np.zeros(36))
            msg = T["nav_msgs/msg/Odometry"](header=header(k), child_frame_id="body",
                                             pose=pose, twist=twist)
            t = T0_NS + k * 50_000_000
            w.write(odom, t, ts.serialize_cdr(msg, "nav_msgs/msg/Odometry"))
            if k % 2 == 0:
                wr = T["geometry_msgs/msg/WrenchStamped"](header=header(k), wrench=T[
                    "geometry_msgs/msg/Wrench"](force=vec(10.0 + k, 0, 1.0), torque=vec(0, 0.2, 0.3)))
                w.write(wrench, t, ts.serialize_cdr(wr, "geometry_msgs/msg/WrenchStamped"))
                layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
                a = T["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.array(
                    [60.0 * k, 120.0, 180.0, 240.0]))
                w.write(arr, t, ts.serialize_cdr(a, "std_msgs/msg/Float64MultiArray"))
                j = T["sensor_msgs/msg/JointState"](header=header(k), name=["t1", "t2"],
                                                    position=np.zeros(2),
                                                    velocity=np.array([1.0, 2.0 + k]),
                                                    effort=np.zeros(2))
                w.write(joints, t, ts.serialize_cdr(j, "sensor_msgs/msg/JointState"))
    return next(bag.glob("*.mcap"))


ROS_MAPPING = """
[time]
source = "header.stamp"
[channels.u]
source = "/odom:twist.twist.linear.x"
[channels.x]
source = "/odom:pose.pose.position.x"
[channels.z]
source = "/odom:pose.pose.position.z"
sign = -1
[channels.psi]
source = "/odom:pose.pose.orientation@yaw"
[channels.X]
source = "/wrench:wrench.force.x"
[channels.N]
source = "/wrench:wrench.torque.z"
[channels.n_1]
source = "/rpm:data[0]"
unit = "rpm"
[channels.n_2]
source = "/joints:velocity[1]"
"""


def test_ros2_bag_written_by_rosbags(tmp_path):
    mcap_path = _rosbag(tmp_path)
    topics = {t["topic"]: t for t in info(mcap_path.parent)["topics"]}  # the bag folder
    assert topics["/odom"]["type"] == "nav_msgs/msg/Odometry"
    assert topics["/odom"]["messages"] == 40 and topics["/wrench"]["messages"] == 20
    res = ingest(mcap_path, mapping_from_text(ROS_MAPPING))
    f = res.frame
    assert res.metadata["rate_hz"] == 20.0 and len(f) == 39 * 1 + 1
    np.testing.assert_allclose(f["u"], 0.5 + 0.01 * np.arange(40), atol=1e-12)
    np.testing.assert_allclose(f["z"], 2.0)
    np.testing.assert_allclose(f["psi"], 0.05 * np.arange(40), atol=1e-9)
    # 10 Hz command channel held, 10 Hz continuous channel interpolated
    np.testing.assert_allclose(f["X"][:4], [10, 10, 12, 12])
    np.testing.assert_allclose(f["n_1"][:39], np.arange(39), atol=1e-9)
    np.testing.assert_allclose(f["n_2"][:3], [2.0, 3.0, 4.0])
    assert res.start_time_utc.isoformat() == "2024-06-01T10:00:00+00:00"


@needs(FIXTURES.exists(), "shared MCAP fixtures")
def test_info_on_files_written_by_libmcap_and_go():
    talker = info(FIXTURES / "talker" / "talker.mcap")
    assert talker["library"].startswith("mcap go")
    got = {t["topic"]: (t["type"], t["messages"]) for t in talker["topics"]}
    assert got["/topic"] == ("std_msgs/msg/String", 10)
    assert got["/rosout"] == ("rcl_interfaces/msg/Log", 10)
    assert talker["messages"] == 20 and talker["duration_s"] == pytest.approx(4.53, abs=0.01)
    cdr = info(FIXTURES / "cdr_test" / "cdr_test_0.mcap")
    assert cdr["library"] == "libmcap 0.8.0"
    got = {t["topic"]: (t["type"], t["messages"]) for t in cdr["topics"]}
    assert got == {"/test_topic": ("test_msgs/msg/BasicTypes", 3),
                   "/array_topic": ("test_msgs/msg/Arrays", 4)}


@needs(FIXTURES.exists(), "shared MCAP fixtures")
def test_ingest_libmcap_cdr_fixture():
    m = mapping_from_dict({"resample": {"rate_hz": 100},
                           "extra": {"i32": {"source": "/test_topic:int32_value",
                                             "unit": "dimensionless"}}})
    f = ingest(FIXTURES / "cdr_test" / "cdr_test_0.mcap", m).frame
    assert f["i32"].iloc[0] == 123


def test_unknown_topic_and_field_are_mapping_errors(multirate):
    _, path, _ = multirate
    with pytest.raises(MappingError, match=r"channels\.u\.source: topic '/nav/stat' not in"):
        ingest(path, mapping_from_dict({"channels": {"u": {"source": "/nav/stat:twist.u"}}}))
    with pytest.raises(MappingError, match=r"field 'twist.uu' not found in 800 messages"):
        ingest(path, mapping_from_dict({"channels": {"u": {"source": "/nav/state:twist.uu"}}}))


def _complete_messages(data: bytes, topics: set[str]) -> int:
    """Messages on ``topics`` in the complete chunks of ``data`` (mcap's own stream reader)."""
    import io

    from mcap.exceptions import McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    channels, n = {}, 0
    try:
        for rec in StreamReader(io.BytesIO(data), skip_magic=False).records:
            if isinstance(rec, Channel):
                channels[rec.id] = rec.topic
            elif isinstance(rec, Message):
                n += channels[rec.channel_id] in topics
    except (McapError, EOFError):
        pass
    return n


def test_mcap_cut_short_keeps_its_complete_chunks(tmp_path):
    from auvlog.errors import QualityError
    from auvlog.ingest.mapping import load_mapping

    src = REPO / "sample_logs" / "field-test-2.mcap"
    mapping = load_mapping(REPO / "sample_logs" / "field-test-2.map.toml")
    data = src.read_bytes()
    cut = tmp_path / "half.mcap"
    cut.write_bytes(data[: len(data) // 2])
    res = ingest(cut, mapping)
    q = res.quality
    full = ingest(src, mapping).frame
    topics = {ch.topic for ch in mapping.channels.values()}
    assert 0 < q.rows_read == _complete_messages(data[: len(data) // 2], topics)
    assert q.bad_data == 1 and len(full) / 2 > len(res.frame) > len(full) / 3
    (reason,) = q.bad_data_detail
    assert reason.startswith(f"truncated MCAP: the file ends inside a chunk at byte "
                             f"{len(data) // 2} (the chunk from byte ")
    np.testing.assert_array_equal(res.frame["t"][:1000], full["t"][:1000])
    with pytest.raises(QualityError, match="the log is cut short"):
        ingest(cut, mapping, strict=True)
    d = info(cut)
    assert d["truncated"] == reason and d["read_from"] == "scan"
    assert d["messages"] == _complete_messages(data[: len(data) // 2], {
        t["topic"] for t in info(src)["topics"]}) and info(src)["truncated"] is None
    # cut between records (after a chunk's message indexes): nothing half-read
    with src.open("rb") as f:
        second = make_reader(f).get_summary().chunk_indexes[1].chunk_start_offset
    cut.write_bytes(data[:second])
    assert list(ingest(cut, mapping).quality.bad_data_detail) == [
        f"truncated MCAP: the file ends at byte {second}, between records, without its data "
        f"end record (anything after it lost)"]
    for n, where in ((100, "cut at byte 100 inside its first record"),
                     (5, "cut inside its magic bytes at byte 5")):
        cut.write_bytes(data[:n])
        for call in (lambda: ingest(cut, mapping), lambda: info(cut)):
            with pytest.raises(LogFormatError, match=f"truncated MCAP file \\({where}: nothing"):
                call()


def test_cli_says_where_an_mcap_was_cut(tmp_path):
    from typer.testing import CliRunner

    from auvlog_cli.app import app

    data = (REPO / "sample_logs" / "field-test-2.mcap").read_bytes()
    cut = tmp_path / "half.mcap"
    cut.write_bytes(data[: len(data) // 2])
    said = f"truncated MCAP: the file ends inside a chunk at byte {len(data) // 2}"
    res = CliRunner().invoke(app, ["ingest", str(cut), "--map", str(
        REPO / "sample_logs" / "field-test-2.map.toml"), "--out", str(tmp_path / "h.parquet")])
    assert res.exit_code == 0 and f"\n  {said}" in res.stdout, res.output
    res = CliRunner().invoke(app, ["info", str(cut)])
    assert res.exit_code == 0 and f"\n  {said}" in res.stdout, res.output


def test_truncated_and_corrupt_mcap(multirate, tmp_path):
    _, path, map_path = multirate
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2] + data[-8:])  # closing magic: not cut, corrupt
    with pytest.raises(LogFormatError, match="truncated MCAP file \\(a record of"):
        ingest(cut, map_path)
    bad = bytearray(data)
    bad[len(data) // 3: len(data) // 3 + 64] = b"\xff" * 64
    (tmp_path / "bad.mcap").write_bytes(bytes(bad))
    with pytest.raises(LogFormatError, match="MCAP"):
        ingest(tmp_path / "bad.mcap", map_path)


def test_export_round_trips(multirate, tmp_path):
    _, path, map_path = multirate
    pq = tmp_path / "f2.parquet"
    res = ingest_to_parquet(path, pq, mapping=map_path)
    for fmt in ("mcap", "csv"):
        out = export_table(pq, fmt, tmp_path / f"e.{fmt}").out
        back = ingest(out).frame
        assert list(back.columns) == list(res.frame.columns)
        np.testing.assert_allclose(back.to_numpy(float), res.frame.to_numpy(float),
                                   rtol=1e-9, atol=1e-9)
    assert (tmp_path / "e.csv").read_text().startswith("t[s],time_utc,u[m/s],v[m/s]")


def test_export_any_write_table_output(tmp_path):
    import pandas as pd

    frame = pd.DataFrame({"t": [0.0, 0.1], "u": [1.0, np.nan], "lambda_hat_1": [0.9, 0.8]})
    src = write_table(frame, tmp_path / "replay.parquet", units={"lambda_hat_1": "1"},
                      metadata={"start_time_utc": "2024-06-01T10:00:00+00:00"})
    out = export_table(src, "mcap", tmp_path / "replay.mcap").out
    with out.open("rb") as fh:
        msgs = [(c.topic, json.loads(m.data)) for _, c, m in make_reader(fh).iter_messages()]
    assert ("/auvlog/extra", {"t": 0.1, "lambda_hat_1": 0.8}) in msgs
    assert ("/auvlog/nav", {"t": 0.1, "u": None}) in msgs
    assert info(out)["start_time_utc"].startswith("2024-06-01T10:00:00")
    frame2, _ = read_table(src)
    assert len(frame2) == 2


def test_random_corruption_gives_only_auvlog_errors(multirate, tmp_path):
    from auvlog.errors import AuvlogError

    _, path, map_path = multirate
    data = path.read_bytes()
    rng = np.random.default_rng(7)
    bad = tmp_path / "fuzz.mcap"
    failures = 0
    for k in range(45):
        b = bytearray(data)
        if k % 3 == 0:
            pos = int(rng.integers(0, len(b)))
            b[pos:pos + 16] = rng.bytes(16)
        elif k % 3 == 1:
            b = b[: int(rng.integers(0, len(b)))]
        else:
            b[int(rng.integers(0, 4000))] ^= 0xFF
        bad.write_bytes(bytes(b))
        for call in (lambda: ingest(bad, map_path).quality.bad_data, lambda: info(bad)["truncated"]):
            try:
                failures += bool(call())  # a file cut short is read up to the cut and says so
            except AuvlogError:
                failures += 1
    assert failures > 45  # most corruptions are detected (chunk CRCs), none crash
