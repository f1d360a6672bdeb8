"""The CLI's MCAP recordings read by the official Python reader (`mcap`), with
the messages decoded by the official protobuf decoder (`mcap-protobuf-support`)."""

import json

import pytest

mcap_reader = pytest.importorskip("mcap.reader")
mcap_protobuf = pytest.importorskip("mcap_protobuf.decoder")


def test_recording_reads_with_the_python_mcap_reader(cli, tmp_path):
    f = tmp_path / "paper.mcap"
    report = json.loads(cli("simulate", "--estimator", "zoh", "--json", "--mcap", f).stdout)
    zoh = report["estimators"]["zoh"]
    with open(f, "rb") as fh:
        r = mcap_reader.make_reader(fh, decoder_factories=[mcap_protobuf.DecoderFactory()])
        summary = r.get_summary()
        assert summary is not None, "no summary section (file not indexed)"
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/events", "/zoh/scene", "/zoh/agents", "/zoh/metrics", "/zoh/formation_error"}
        assert {c.message_encoding for c in summary.channels.values()} == {"protobuf"}
        names = {s.name: s.encoding for s in summary.schemas.values()}
        assert names["foxglove.SceneUpdate"] == "protobuf"
        assert names["foxglove.PointCloud"] == "protobuf"
        eta, senders, n, last, clouds = [], 0, 0, -1, 0
        for schema, channel, message, m in r.iter_decoded_messages(log_time_order=True):
            n += 1
            assert message.log_time >= last
            last = message.log_time
            if channel.topic == "/zoh/metrics":
                # Log time = simulated time t_k.
                assert message.log_time == round(m.t * 1e9)
                eta.append(m.eta_norm)
            elif channel.topic == "/events":
                senders += len(m.agents)
            elif channel.topic == "/zoh/agents":
                # Raw bytes: 24 per agent, the agent numbers at offset 16.
                assert m.point_stride == 24
                assert len(m.data) == 24 * 3
                ids = [int.from_bytes(m.data[24 * i + 16 : 24 * i + 20], "little") for i in range(3)]
                assert ids == [1, 2, 3]
                clouds += 1
            elif channel.topic == "/zoh/scene":
                agents = [e for e in m.entities if e.id == "agents"][0]
                assert len(agents.arrows) == 3
                q = agents.arrows[0].pose.orientation
                assert q.z**2 + q.w**2 == pytest.approx(1.0)
        assert n == summary.statistics.message_count
        assert len(eta) == zoh["steps"] == clouds
        assert sum(eta) / len(eta) == pytest.approx(zoh["mean_eta"], rel=1e-12)
        assert senders == zoh["events"]
        assert sorted(a.name for a in r.iter_attachments()) == ["scenario.toml", "synthesis.json"]
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert meta["etfc"]["agents"] == "3"


def test_paper_recording_is_in_log_time_order_in_the_file(cli, tmp_path):
    # Three estimators run one after another, each from t = 0; the file still
    # holds their messages in log-time order (read in file order, not sorted).
    f = tmp_path / "paper.mcap"
    cli("paper", "--mcap", f)
    with open(f, "rb") as fh:
        r = mcap_reader.make_reader(fh)
        times = [m.log_time for _, _, m in r.iter_messages(log_time_order=False)]
        per_topic = {}
        for _, c, m in r.iter_messages(log_time_order=False):
            per_topic.setdefault(c.topic, []).append(m.sequence)
    assert len(times) == r.get_summary().statistics.message_count
    assert all(a <= b for a, b in zip(times, times[1:]))
    assert times[0] == 0 and times[-1] == 10_000_000_000
    for topic in ("/zoh/metrics", "/ole/metrics", "/cle/metrics"):
        assert per_topic[topic] == list(range(1001)), topic
