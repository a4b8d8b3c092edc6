"""`pantilt capture --live`, watched by a Foxglove client that no one here wrote the schemas
of: the protocol over a plain WebSocket library (`websockets`), the messages decoded with
Foxglove's own `foxglove-schemas-protobuf`. A pseudo-terminal stands for the rig's serial
port; a serpentine scan's log is replayed into it line by line."""

from __future__ import annotations

import json
import os
import pty
import shutil
import socket
import struct
import subprocess
import threading
import time
import tty
from pathlib import Path
from typing import Any

import numpy as np
import plyfile  # type: ignore[import-untyped]
import pytest
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud  # type: ignore[import-untyped]
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage  # type: ignore[import-untyped]
from websockets.sync.client import connect


def pantilt_bin() -> str:
    found = os.environ.get("PANTILT_BIN") or shutil.which("pantilt")
    if not found or not Path(found).exists():
        pytest.fail("the pantilt binary: set PANTILT_BIN (scripts/test-all does)")
    return found


def rig_port() -> tuple[int, str]:
    """A pseudo-terminal: the rig's end (a descriptor) and the port's path."""
    master, slave = pty.openpty()
    tty.setraw(slave)
    name = os.ttyname(slave)
    os.close(slave)
    return master, name


def replay(master: int, lines: list[bytes], rate: float) -> None:
    """Writes `lines` to the rig's end of the pseudo-terminal at `rate` lines a second."""
    t = time.time()
    for i, line in enumerate(lines):
        os.write(master, line)
        wait = t + (i + 1) / rate - time.time()
        if wait > 0:
            time.sleep(wait)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def serial_log() -> tuple[list[bytes], int]:
    """A serpentine scan of a wall and floor as a sketch prints it, with two bad lines."""
    lines = [b"Scanner ready\r\n", b"pan,tilt,distance\r\n"]
    samples = 0
    for r in range(24):
        tilt = -23.0 + 2.0 * r
        cols = list(range(-60, 61, 2))
        for pan in cols if r % 2 == 0 else cols[::-1]:
            a, b = np.radians(pan), np.radians(tilt)
            d = min(3.0 / (np.cos(a) * np.cos(b)), 1.2 / max(-np.sin(b), 1e-9))
            lines.append(f"{pan},{tilt},{d:.3f}\r\n".encode())
            samples += 1
        if r == 10:
            lines.append(b"12,3\xff,1\r\n")  # a wrong baud's bytes
            lines.append(b"14,-3,ERR\r\n")
    return lines, samples


class Client:
    """A Foxglove WebSocket client: subscribes to every channel, keeps what arrives."""

    def __init__(self, url: str) -> None:
        self.ws = connect(url, subprotocols=["foxglove.sdk.v1"]).__enter__()  # type: ignore[list-item]
        self.channels: dict[int, str] = {}
        self.messages: list[tuple[str, bytes]] = []
        while not self.channels:
            msg = self.ws.recv(timeout=10)
            if isinstance(msg, str):
                op = json.loads(msg)
                if op["op"] == "advertise":
                    self.channels = {c["id"]: c["topic"] for c in op["channels"]}
        subs = [{"id": cid, "channelId": cid} for cid in self.channels]
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        self.thread = threading.Thread(target=self.read, daemon=True)
        self.thread.start()

    def read(self) -> None:
        try:
            while True:
                msg = self.ws.recv()
                if isinstance(msg, bytes) and msg[0] == 1:  # MessageData
                    sub, _time = struct.unpack_from("<IQ", msg, 1)
                    self.messages.append((self.channels[sub], msg[13:]))
        except Exception:
            return  # the server closed the connection at the capture's end

    def of(self, topic: str) -> list[bytes]:
        return [m for t, m in list(self.messages) if t == topic]


def clouds(client: Client) -> list[np.ndarray[Any, Any]]:
    out = []
    for m in client.of("/pantilt/points"):
        pc = PointCloud()
        pc.ParseFromString(m)
        names = [f.name for f in pc.fields]
        assert names == ["x", "y", "z", "range", "intensity"], names
        assert pc.frame_id == "site" and pc.point_stride == 20
        out.append(np.frombuffer(pc.data, dtype="<f4").reshape(-1, 5))
    return out


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


def test_a_foxglove_client_watches_the_room_appear(tmp_path: Path) -> None:
    lines, samples = serial_log()
    master, name = rig_port()
    port = free_port()
    capture = subprocess.Popen(
        [pantilt_bin(), "capture", name, "-o", "scan.ply", "--live", f"127.0.0.1:{port}",
         "--until", "idle=4"],
        cwd=tmp_path, stderr=subprocess.PIPE, text=True,
    )
    assert capture.stderr is not None
    said = []
    for line in capture.stderr:
        said.append(line)
        if "live view at" in line:
            break
    assert f"ws://127.0.0.1:{port}" in "".join(said), said
    early = Client(f"ws://127.0.0.1:{port}")
    replay(master, lines, 500)
    time.sleep(1.5)
    # A client that connects after the last line: its first cloud holds every point so far.
    late = Client(f"ws://127.0.0.1:{port}")
    capture.wait(timeout=60)
    rest = capture.stderr.read()
    assert capture.returncode == 0, rest
    os.close(master)
    early.thread.join(timeout=10)
    late.thread.join(timeout=10)

    # The cloud the capture wrote (seed frame: y right) is the live one (FLU: y left).
    ply = plyfile.PlyData.read(str(tmp_path / "scan.ply"))["vertex"]
    written = np.stack([ply["x"], -ply["y"], ply["z"]], axis=1).astype(np.float32)
    assert len(written) == samples
    seen = clouds(early)
    sizes = [len(c) for c in seen]
    assert sizes == sorted(sizes) and len(set(sizes)) >= 4, f"the cloud grows: {sizes}"
    final = seen[-1]
    assert len(final) == samples
    np.testing.assert_array_equal(final[:, :3], written)
    # The range field is the sample's distance, metres.
    d = np.array([float(l.split(b",")[2]) for l in lines[2:] if l.count(b",") == 2
                  and b"ERR" not in l and b"\xff" not in l])
    np.testing.assert_allclose(final[:, 3], d, rtol=1e-6)
    late_clouds = clouds(late)
    assert late_clouds and len(late_clouds[0]) == samples

    # The status: the counts are the summary's.
    status = [json.loads(m) for m in early.of("/pantilt/status")]
    last = status[-1]
    assert last["samples"] == samples and last["bad_lines"] == 2, last
    assert last["port"] == "ended"
    assert last["rows"] == 24 and last["rows_expected"] is None and "ERR" in last["last_bad_line"], last
    assert f"read {samples}, written {samples}" in rest and "2 bad lines" in rest, rest
    assert last["pan"] == -60.0 and last["tilt"] == 23.0  # the last row runs back to -60

    # The range image is the scan's grid, as `pantilt range-image` of the log makes it.
    images = early.of("/pantilt/range_image")
    assert images
    image = RawImage()
    image.ParseFromString(images[-1])
    assert image.encoding == "rgb8" and len(image.data) == image.width * image.height * 3
    made = subprocess.run(
        [pantilt_bin(), "range-image", "scan.log", "-o", "range.png", "--on-bad-line", "skip"],
        cwd=tmp_path, capture_output=True, text=True,
    )
    assert made.returncode == 0, made.stderr
    assert (image.width, image.height) == png_size(tmp_path / "range.png") == (61, 24)
    pixels = np.frombuffer(image.data, np.uint8).reshape(image.height, image.width, 3)
    assert (pixels.sum(axis=2) > 0).all(), "every bin of the grid holds a sample"


def test_capture_hands_out_chunks_as_they_arrive(tmp_path: Path) -> None:
    import pantilt

    lines, samples = serial_log()
    master, name = rig_port()
    capture = pantilt.capture(
        name, tmp_path / "scan.ply", log=tmp_path / "scan.log", until_idle=1.5
    )
    sent_all = threading.Event()

    def rig() -> None:
        replay(master, lines, 800)
        sent_all.set()

    threading.Thread(target=rig, daemon=True).start()
    points, raw, early = [], [], 0
    for p, s in capture:
        assert p.shape == s.shape and p.shape[1] == 3 and p.dtype == np.float32
        points.append(p)
        raw.append(s)
        early += 0 if sent_all.is_set() else 1
    os.close(master)
    assert early >= 5, f"only {early} chunks before the scan's end: not live"
    got, taken = np.concatenate(points), np.concatenate(raw)
    assert len(got) == samples and np.isfinite(got).all()
    ply = plyfile.PlyData.read(str(tmp_path / "scan.ply"))["vertex"]
    np.testing.assert_array_equal(got, np.stack([ply["x"], ply["y"], ply["z"]], axis=1))
    assert taken[0][1:].tolist() == [-60.0, -23.0]  # the samples as read: pan, tilt
    assert capture.counts is not None and capture.counts.read == samples
    assert capture.counts.bad_lines == 2
    assert capture.ended is not None and "silent" in capture.ended
    assert (tmp_path / "scan.log").read_bytes() == b"".join(lines)


def test_ctrl_c_ends_a_capture_with_its_output(tmp_path: Path) -> None:
    import signal
    import sys

    lines, _ = serial_log()
    master, name = rig_port()
    (tmp_path / "cap.py").write_text(
        "import pantilt, sys\n"
        "scan = pantilt.capture(sys.argv[1], 'scan.ply')\n"
        "n = 0\n"
        "try:\n"
        "    for points, samples in scan:\n"
        "        n += len(points)\n"
        "        print(n, flush=True)\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', scan.counts.read, scan.counts.written, scan.ended, flush=True)\n"
    )
    child = subprocess.Popen(
        [sys.executable, "cap.py", name], cwd=tmp_path, stdout=subprocess.PIPE, text=True
    )
    assert child.stdout is not None
    os.write(master, b"".join(lines[:200]))
    first = child.stdout.readline()
    assert int(first) > 0, first
    time.sleep(0.3)
    child.send_signal(signal.SIGINT)
    rest = child.stdout.read()
    child.wait(timeout=30)
    os.close(master)
    last = rest.strip().splitlines()[-1].split()
    assert last[0] == "interrupted" and last[3] == "stopped", rest
    read, written = int(last[1]), int(last[2])
    assert read == written > 0
    ply = plyfile.PlyData.read(str(tmp_path / "scan.ply"))["vertex"]
    assert len(ply) == written
