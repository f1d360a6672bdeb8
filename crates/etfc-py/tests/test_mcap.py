"""The CLI's MCAP recordings read by the official Python reader (`mcap`)."""

import json

import pytest

mcap_reader = pytest.importorskip("mcap.reader")


def test_recording_reads_with_the_python_mcap_reader(cli, tmp_path):
    f = tmp_path / "paper.mcap"
    report = json.loads(cli("simulate", "--estimator", "zoh", "--json", "--mcap", f).stdout)
    zoh = report["estimators"]["zoh"]
    with open(f, "rb") as fh:
        r = mcap_reader.make_reader(fh)
        summary = r.get_summary()
        assert summary is not None, "no summary section (file not indexed)"
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/events", "/zoh/scene", "/zoh/agents", "/zoh/metrics", "/zoh/formation_error"}
        names = {s.name for s in summary.schemas.values()}
        assert {"foxglove.SceneUpdate", "foxglove.PointCloud"} <= names
        eta, senders, n, last = [], 0, 0, -1
        for schema, channel, message in r.iter_messages(log_time_order=True):
            n += 1
            assert message.log_time >= last
            last = message.log_time
            v = json.loads(message.data)
            if channel.topic == "/zoh/metrics":
                # Log time = simulated time t_k.
                assert message.log_time == round(v["t"] * 1e9)
                eta.append(v["eta_norm"])
            elif channel.topic == "/events":
                senders += len(v["agents"])
        assert n == summary.statistics.message_count
        assert len(eta) == zoh["steps"]
        assert sum(eta) / len(eta) == pytest.approx(zoh["mean_eta"], rel=1e-12)
        assert senders == zoh["events"]
        assert sorted(a.name for a in r.iter_attachments()) == ["scenario.toml", "synthesis.json"]
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert meta["etfc"]["agents"] == "3"
