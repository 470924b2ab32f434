"""rosbag2 recordings: a split, zstd-compressed (file or message) bag of a whole hand with
joints that are not fingers, read as one log; checked against rosbags' own reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import zstandard

from softcontact.config import load_pipeline
from softcontact.ingest import read_log
from softcontact.ingest.commands import scan_logs
from tests.ingest.ingest_helpers import (
    JOINT_STATE_DEF,
    closing,
    encode_joint_state,
    mcap_writer,
    split_time,
    write_joint_state_mcap,
)

HAND = Path(__file__).parents[2] / "pipelines" / "dr_hand.toml"
JOINTS = ("rh_thumb", "rh_index", "rh_middle", "rh_ring", "rh_little", "wrist")
FINGERS = JOINTS[:5]


def _hand_closing(n: int = 2000):
    t, cur, phi = closing(n=n)
    return {name: (t, cur * (1 + 0.05 * k), phi * (1 + 0.02 * k)) for k, name in enumerate(JOINTS)}


def _write_part(path: Path, joints: dict, lo: int, hi: int, message_zstd: bool) -> None:
    names = list(joints)
    t = joints[names[0]][0]
    cctx = zstandard.ZstdCompressor()
    with open(path, "wb") as f:
        w = mcap_writer(f, compression="none")
        sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", JOINT_STATE_DEF.encode())
        cid = w.register_channel("/joint_states", "cdr", sid)
        for i in range(lo, hi):
            sec, nsec = split_time(t[i])
            data = encode_joint_state(
                sec,
                nsec,
                names,
                [joints[n][2][i] for n in names],
                [joints[n][1][i] for n in names],
            )
            if message_zstd:
                data = cctx.compress(data)
            ns = sec * 10**9 + nsec
            w.add_message(cid, log_time=ns, data=data, publish_time=ns, sequence=i)
        w.finish()


def write_bag(folder: Path, joints: dict, *, mode: str = "file", parts: int = 2) -> Path:
    """A rosbag2 folder as ``ros2 bag record -s mcap --max-bag-size ... --compression-mode
    <mode> --compression-format zstd`` leaves it: split files and metadata.yaml."""
    folder.mkdir(parents=True)
    n = len(next(iter(joints.values()))[0])
    bounds = np.linspace(0, n, parts + 1).astype(int)
    rel = []
    for k in range(parts):
        name = f"{folder.name}_{k}.mcap"
        _write_part(folder / name, joints, bounds[k], bounds[k + 1], mode == "message")
        if mode == "file":
            raw = (folder / name).read_bytes()
            (folder / (name + ".zstd")).write_bytes(zstandard.ZstdCompressor().compress(raw))
            (folder / name).unlink()
            name += ".zstd"
        rel.append(name)
    t = next(iter(joints.values()))[0]
    start = int(t[0] * 1e9)
    dur = int((t[-1] - t[0]) * 1e9)
    files = "".join(
        f"""    - path: {r}
      starting_time:
        nanoseconds_since_epoch: {start}
      duration:
        nanoseconds: {dur}
      message_count: {bounds[k + 1] - bounds[k]}
"""
        for k, r in enumerate(rel)
    )
    listed = "".join(f"    - {r}\n" for r in rel)
    (folder / "metadata.yaml").write_text(
        f"""rosbag2_bagfile_information:
  version: 8
  storage_identifier: mcap
  duration:
    nanoseconds: {dur}
  starting_time:
    nanoseconds_since_epoch: {start}
  message_count: {n}
  topics_with_message_count:
    - topic_metadata:
        name: /joint_states
        type: sensor_msgs/msg/JointState
        serialization_format: cdr
        offered_qos_profiles: ""
      message_count: {n}
  compression_format: {"zstd" if mode != "none" else '""'}
  compression_mode: {mode.upper() if mode != "none" else '""'}
  relative_file_paths:
{listed}  files:
{files}  custom_data: ~
  ros_distro: humble
"""
    )
    return folder


@pytest.mark.parametrize("mode", ["file", "message", "none"])
def test_split_compressed_bag_is_one_log(tmp_path: Path, mode: str) -> None:
    joints = _hand_closing()
    bag = write_bag(tmp_path / "grasp_07", joints, mode=mode)
    hand = load_pipeline(HAND)
    for given in (bag, bag / "metadata.yaml"):
        lr = read_log(given, hand)
        assert lr.log_id == "grasp_07"
        assert lr.format == "rosbag2"
        by = {f.finger: f for f in lr.fingers}
        assert set(by) == set(JOINTS)
        assert by["wrist"].status == "unmapped"
        assert "not estimated" in by["wrist"].message
        for name in FINGERS:
            assert by[name].status == "ok", by[name].message
            assert by[name].n_samples == 2000  # both halves, not two closings
    whole = write_joint_state_mcap(tmp_path / "whole.mcap", joints, compression="none")
    ref = {f.finger: f for f in read_log(whole, hand).fingers}
    for name in FINGERS:
        np.testing.assert_array_equal(
            by[name].samples.column("theta_a_rad"), ref[name].samples.column("theta_a_rad")
        )


def test_bag_read_independently_with_rosbags(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    joints = _hand_closing(n=600)
    bag = write_bag(tmp_path / "hand_bag", joints, mode="file", parts=3)
    store = get_typestore(Stores.ROS2_HUMBLE)
    times, thumb = [], []
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            assert tuple(msg.name) == JOINTS
            times.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            thumb.append(msg.position[0])
    ours = {f.finger: f for f in read_log(bag, load_pipeline(HAND)).fingers}["rh_thumb"]
    np.testing.assert_allclose(ours.samples.column("t_s").to_numpy(), times, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(ours.samples.column("motor_position_rad").to_numpy(), thumb)


def test_folder_scan_takes_the_bag_whole(tmp_path: Path) -> None:
    write_bag(tmp_path / "logs" / "bag_a", _hand_closing(n=300), mode="file")
    (tmp_path / "logs" / "x.csv").write_text("time_s,current_a,position_rad\n")
    found, _ = scan_logs([tmp_path / "logs"])
    assert [p.name for p in found] == ["bag_a", "x.csv"]
    found, _ = scan_logs([tmp_path / "logs" / "bag_a" / "metadata.yaml"])
    assert [p.name for p in found] == ["bag_a"]


def test_bad_metadata_one_line(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "b", _hand_closing(n=300), mode="file")
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace("b_1.mcap.zstd\n", "missing.mcap.zstd\n", 1))
    lr = read_log(bag, load_pipeline(HAND))
    assert lr.status == "failed"
    msg = lr.fingers[0].message
    assert "'missing.mcap.zstd' is missing" in msg and "\n" not in msg


def test_run_whole_hand_bag(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from softcontact.cli import app

    bag = write_bag(tmp_path / "hand_run", _hand_closing(), mode="message")
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["run", str(bag), "--out", str(out), "-p", str(HAND)])
    assert res.exit_code in (0, 3), res.output
    logs = pq.read_table(out / "ingested" / "logs.parquet").to_pylist()
    assert {r["finger"]: r["status"] for r in logs}["wrist"] == "unmapped"
    contacts = pq.read_table(out / "estimates" / "contacts.parquet").to_pylist()
    assert sorted(r["finger"] for r in contacts) == sorted(FINGERS)
