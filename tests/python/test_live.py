"""`live=`: a Python session served over the Foxglove WebSocket protocol
(`foxglove.websocket.v1`), read by a real client: advertise, subscribe,
binary messageData, each message checked against its advertised schema."""

import json
import socket
import struct
import threading
import time

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

import sma
from test_daq import sma_bin  # noqa: F401 (the fixture)

SUBPROTOCOL = "foxglove.websocket.v1"


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def connect_when_up(url):
    """The server starts in the session's thread: try until it listens."""
    for _ in range(200):
        try:
            return connect(url, subprotocols=[SUBPROTOCOL])
        except OSError:
            time.sleep(0.05)
    pytest.fail(f"nothing listens on {url}")


TYPES = {
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
    "string": lambda v: isinstance(v, str),
}


def check_against(schema, message):
    """The schema's required fields are there, every field is one it names
    (`additionalProperties: false`), of its type."""
    assert schema["type"] == "object"
    for field in schema["required"]:
        assert field in message, (field, message)
    for field, value in message.items():
        assert field in schema["properties"], (field, schema["title"])
        kinds = schema["properties"][field]["type"]
        kinds = kinds if isinstance(kinds, list) else [kinds]
        assert any(TYPES[k](value) for k in kinds), (field, value, kinds)


def test_the_check_can_fail():
    schema = {"type": "object", "title": "t", "required": ["a"],
              "properties": {"a": {"type": "integer"}}}
    check_against(schema, {"a": 1})
    for bad in ({}, {"a": 1.5}, {"a": True}, {"a": 1, "b": 2}):
        with pytest.raises(AssertionError):
            check_against(schema, bad)


def watch(port, name):
    """A Foxglove client of the server on `port`, subscribed to every channel
    it advertises, until the server closes: the channels by topic and the
    messages received per topic, (log time, message) each."""
    messages = {}
    with connect_when_up(f"ws://127.0.0.1:{port}") as ws:
        assert ws.subprotocol == SUBPROTOCOL
        info = json.loads(ws.recv())
        assert info["op"] == "serverInfo" and info["name"] == name
        advertise = json.loads(ws.recv())
        assert advertise["op"] == "advertise"
        channels = {c["topic"]: c for c in advertise["channels"]}
        assert set(channels) == {"/sma/samples", "/sma/actions", "/sma/episodes", "/sma/goal"}
        subs = dict(enumerate(channels.values(), start=1))
        ws.send(json.dumps({
            "op": "subscribe",
            "subscriptions": [{"id": i, "channelId": c["id"]} for i, c in subs.items()],
        }))
        try:
            while True:
                frame = ws.recv()
                assert isinstance(frame, bytes), frame
                opcode, sub, log_time = struct.unpack_from("<BIQ", frame)
                assert opcode == 1
                body = json.loads(frame[13:])
                messages.setdefault(subs[sub]["topic"], []).append((log_time, body))
        except ConnectionClosed:
            pass  # the session ended and the server closed
    for topic, c in channels.items():
        assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
        schema = json.loads(c["schema"])
        for _, body in messages.get(topic, []):
            check_against(schema, body)
    return channels, messages


def test_learning_is_served_live_with_the_logs_schemas():
    port = free_port()
    result = {}

    def session():
        try:
            result["policy"] = sma.learn(
                episodes=8, seed=3, live=f"127.0.0.1:{port}", live_wait=1, live_rate=0
            )
        except BaseException as e:  # handed to the test's thread
            result["error"] = e

    worker = threading.Thread(target=session)
    worker.start()
    channels, messages = watch(port, "sma.learn")
    worker.join()
    assert "error" not in result, result.get("error")
    for topic in channels:
        assert messages.get(topic), f"nothing on {topic}"
    episodes = [b["episode"] for _, b in messages["/sma/episodes"]]
    assert episodes == list(range(1, 9)), "every episode, in order (no rate)"
    for log_time, sample in messages["/sma/samples"]:
        assert log_time == round(sample["t_s"] * 1e9), "log time is the plant's clock"
    report = result["policy"].live_report
    assert report.startswith(f"live: 1 client(s) on ws://127.0.0.1:{port}, 0 message(s) dropped"), report
    sent = sum(len(m) for m in messages.values())
    assert f"got {sent}," in report, (sent, report)


def test_no_live_no_report():
    assert sma.learn(episodes=2).live_report is None


def test_a_bad_live_address_is_a_value_error_naming_it():
    with pytest.raises(ValueError, match="nowhere"):
        sma.learn(episodes=2, live="nowhere")
    with pytest.raises(TypeError, match="live"):
        sma.learn(episodes=2, live=8765)


def test_a_port_in_use_is_an_os_error_naming_it():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(OSError, match=f"127.0.0.1:{port}"):
            sma.learn(episodes=2, live=f"127.0.0.1:{port}")


def test_a_daq_serves_its_samples_live_until_closed(sma_bin):
    from test_daq import VirtualDaq

    device = VirtualDaq(sma_bin)
    port = free_port()
    result = {}

    def session():
        d = None
        try:
            d = sma.Daq(device.port, live=f"127.0.0.1:{port}", live_wait=1)
            got = [d.read_sample(), d.hold(2.0, 5.0), d.hold(0.0, 5.0)]
            with d.stream(10.0) as s:
                got += [next(s), next(s)]
            result["before"] = d.live_report
            d.close()
            result["samples"], result["report"] = got, d.live_report
        except BaseException as e:  # handed to the test's thread
            result["error"] = e
        finally:
            if d is not None:
                d.close()  # ends the server, so the client's loop ends

    try:
        worker = threading.Thread(target=session)
        worker.start()
        channels, messages = watch(port, "sma.Daq")
        worker.join()
    finally:
        device.kill()
    assert "error" not in result, result.get("error")
    assert result["before"] is None, "no report while it serves"
    served = [body for _, body in messages["/sma/samples"]]
    assert set(messages) == {"/sma/samples"}
    assert [m["t_s"] for m in served] == [s.t_s for s in result["samples"]]
    assert [m["voltage_v"] for m in served] == [s.voltage_v for s in result["samples"]]
    assert served[1]["strain_pct"] == pytest.approx(result["samples"][1].strain_pct)
    assert result["report"].startswith(f"live: 1 client(s) on ws://127.0.0.1:{port}, 0 message(s) dropped")
    assert "got 5," in result["report"], result["report"]


def test_a_bad_daq_live_address_is_a_value_error_before_the_device_is_opened():
    with pytest.raises(ValueError, match="nowhere:x"):
        sma.Daq("/no/such/port", live="nowhere:x")
