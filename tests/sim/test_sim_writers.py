"""Every writer round-trips through an independent reader (pandas, mcap, mcap_ros2, json)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from softcontact.sim import simulate_hand
from softcontact.sim.commands import Closing
from softcontact.sim.writers import write_csv, write_labels, write_mcap_json, write_mcap_ros2

FINGERS = ["index", "middle", "ring"]


@pytest.fixture(scope="module")
def hand(cfg):
    closings = [
        Closing("index", 7, 0.8, 17.0, 6.0, "ramp"),
        Closing("middle", None, drive="ramp"),
        Closing("ring", 5, 0.5, 16.0, 10.0, "ramp"),
    ]
    return simulate_hand(cfg, closings, seed=5, time_origin="epoch", sample_rate_hz=200.0)


def _arrays(hand):
    t = hand[0].t_s
    cur = np.stack([h.current_a for h in hand])
    pos = np.stack([h.position_rad for h in hand])
    return t, cur, pos


def test_csv_single_finger(tmp_path, hand):
    h = hand[0]
    p = write_csv(
        tmp_path / "a.csv",
        h.t_s,
        ["index"],
        h.current_a,
        h.position_rad,
        comments={"drive": "ramp"},
    )
    assert p.read_text().startswith("# drive: ramp\n")
    d = pd.read_csv(p, comment="#")
    assert list(d.columns) == ["time_s", "current_a", "position_rad"]
    assert d.time_s.to_numpy() == pytest.approx(h.t_s, abs=1e-6, rel=0)
    assert d.current_a.to_numpy() == pytest.approx(h.current_a, abs=1e-6)
    assert d.position_rad.to_numpy() == pytest.approx(h.position_rad, abs=1e-8)


def test_csv_several_fingers(tmp_path, hand):
    t, cur, pos = _arrays(hand)
    p = write_csv(tmp_path / "b.csv", t, FINGERS, cur, pos)
    d = pd.read_csv(p, comment="#")
    assert set(d.finger) == set(FINGERS)
    for k, f in enumerate(FINGERS):
        g = d[d.finger == f]
        assert g.time_s.to_numpy() == pytest.approx(t, abs=1e-6, rel=0)
        assert g.current_a.to_numpy() == pytest.approx(cur[k], abs=1e-6)
        assert g.position_rad.to_numpy() == pytest.approx(pos[k], abs=1e-8)


def test_mcap_ros2_round_trip(tmp_path, hand):
    t, cur, pos = _arrays(hand)
    log_time = t - t[0] + 1.7e9
    p = write_mcap_ros2(tmp_path / "c.mcap", t, FINGERS, cur, pos, log_time_s=log_time)
    with open(p, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == "ros2"
        (schema,) = summary.schemas.values()
        assert schema.name == "sensor_msgs/msg/JointState"
        assert schema.encoding == "ros2msg"
        (channel,) = summary.channels.values()
        assert channel.topic == "/joint_states"
        assert channel.message_encoding == "cdr"
        assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
        rows = []
        for _, _, msg, ros in reader.iter_decoded_messages():
            assert list(ros.name) == FINGERS
            stamp = ros.header.stamp.sec + ros.header.stamp.nanosec * 1e-9
            rows.append((stamp, msg.log_time, list(ros.effort), list(ros.position)))
    assert len(rows) == t.size
    stamps = np.array([r[0] for r in rows])
    assert stamps == pytest.approx(t, abs=1e-6, rel=0)
    assert np.array([r[1] for r in rows]) == pytest.approx(np.round(log_time * 1e9), abs=2)
    assert pytest.approx(cur, abs=1e-12) == np.array([r[2] for r in rows]).T
    assert pytest.approx(pos, abs=1e-12) == np.array([r[3] for r in rows]).T


def test_mcap_json_round_trip(tmp_path, hand):
    t, cur, pos = _arrays(hand)
    p = write_mcap_json(tmp_path / "d.mcap", t, FINGERS, cur, pos)
    got: dict[str, list] = {f: [] for f in FINGERS}
    with open(p, "rb") as fh:
        reader = make_reader(fh)
        for schema, channel, msg in reader.iter_messages():
            assert schema.name == "softcontact.MotorSample"
            assert schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            o = json.loads(msg.data)
            assert set(o) == {"finger", "time_s", "current_a", "position_rad"}
            got[o["finger"]].append((o["time_s"], o["current_a"], o["position_rad"]))
    for k, f in enumerate(FINGERS):
        a = np.array(got[f])
        assert a[:, 0] == pytest.approx(t, abs=1e-9, rel=0)
        assert a[:, 1] == pytest.approx(cur[k], abs=0)
        assert a[:, 2] == pytest.approx(pos[k], abs=0)


def test_hand_fingers_share_a_clock_and_keep_their_truth(hand):
    assert [h.finger for h in hand] == FINGERS
    assert all(np.array_equal(h.t_s, hand[0].t_s) for h in hand)
    assert [h.truth.contact for h in hand] == [True, False, True]
    assert hand[0].truth.dip_position == "B"
    assert hand[2].truth.phalanx == "PIP"


def test_labels_format(tmp_path):
    rows = [
        {
            "log_id": "a",
            "finger": "index",
            "contact": True,
            "link": 7,
            "phalanx": "DIP",
            "position_fraction": 0.4,
            "dip_position": "A",
        },
        {
            "log_id": "b",
            "finger": "index",
            "contact": False,
            "link": None,
            "phalanx": "none",
            "position_fraction": None,
            "dip_position": None,
        },
    ]
    p = write_labels(tmp_path / "labels.csv", rows)
    assert p.read_text().splitlines() == [
        "log_id,finger,contact,link,phalanx,position_fraction,dip_position",
        "a,index,true,7,DIP,0.4,A",
        "b,index,false,,none,,",
    ]
