"""The MCAP logs of `sma`, read by the reference Python reader (the reader
family Foxglove uses), independently of the Rust crate that wrote them."""

import json
import os
import subprocess

import pytest
from mcap.reader import make_reader


def sma_binary():
    path = os.environ.get("SMA_BIN")
    if not path:
        pytest.fail("SMA_BIN must point at the sma binary (the README's test command sets it)")
    return path


def test_a_learning_log_reads_in_python(tmp_path):
    subprocess.run(
        [sma_binary(), "learn", "--episodes", "60", "--eval-cases", "5", "--log", "s.mcap", "--quiet"],
        check=True, cwd=tmp_path, capture_output=True,
    )
    with open(tmp_path / "s.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/sma/samples", "/sma/actions", "/sma/episodes", "/sma/goal"}
        for schema in summary.schemas.values():
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["type"] == "object"
        counts = {}
        last_time = {}
        for schema, channel, message in reader.iter_messages():
            body = json.loads(message.data)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/sma/samples":
                # log time is the plant clock, in ns
                assert message.log_time == round(body["t_s"] * 1e9)
                assert 0.0 <= body["strain_pct"] <= 3.31
                assert message.log_time >= last_time.get("s", 0)
                last_time["s"] = message.log_time
        assert counts["/sma/episodes"] == 60
        assert counts["/sma/goal"] == 60
        assert counts["/sma/samples"] == counts["/sma/actions"] + 60
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata["session"]["command"] == "learn"
        assert "[wire]" in metadata["config"]["toml"]
        attachments = {a.name: a for a in reader.iter_attachments()}
        policy = json.loads(attachments["policy.json"].data)
        assert policy["format"] == "sma-policy" and policy["version"] == 1


def test_a_killed_sessions_log_reads_in_file_order(tmp_path):
    """What a SIGKILL leaves (no summary, the last chunk cut) is readable with
    the non-seeking reader in file order, up to the last whole chunk;
    `make_reader` needs the summary and refuses it."""
    from mcap.exceptions import EndOfFile
    from mcap.reader import NonSeekingReader

    subprocess.run(
        [sma_binary(), "learn", "--episodes", "3000", "--eval-cases", "5", "--log", "s.mcap", "--quiet"],
        check=True, cwd=tmp_path, capture_output=True,
    )
    data = (tmp_path / "s.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 6 // 10])
    recovered = 0
    with open(cut, "rb") as f:
        with pytest.raises(EndOfFile):
            for _schema, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                json.loads(message.data)
                recovered += 1
    assert recovered > 1000
    # sma itself reports the same count.
    out = subprocess.run(
        [sma_binary(), "plot", "cut.mcap", "--kind", "learning-curve", "--out", "c.svg"],
        check=True, cwd=tmp_path, capture_output=True, text=True,
    )
    assert f"truncated (no summary); recovered {recovered} messages" in out.stderr
