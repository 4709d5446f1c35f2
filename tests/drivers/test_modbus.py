"""The Modbus grippers' link (targo.drivers.modbus): a peer that answers fewer registers than the driver reads is one line at connect, exit 3, for the Robotiq and the OnRobot drivers."""

import json

import pytest
from conftest import targo


class ShortReplyPeer:
    """A Modbus TCP peer on loopback that answers every read with `short` registers fewer than asked (a
    device that is not what the cell.toml says, or a damaged frame) and acknowledges every write. Bounded:
    it serves one connection at a time for at most 30 s."""

    def __init__(self, short: int = 1):
        import socket
        import threading

        self.short = short
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.sock.settimeout(30)
        self.port = self.sock.getsockname()[1]
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        import struct
        import time

        end = time.monotonic() + 30
        while time.monotonic() < end:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            with conn:
                conn.settimeout(5)
                try:
                    while True:
                        head = conn.recv(7)
                        if len(head) < 7:
                            break
                        tid, _, length, unit = struct.unpack(">HHHB", head)
                        pdu = conn.recv(length - 1)
                        fn = pdu[0]
                        if fn in (3, 4):  # read holding / input registers
                            count = max(struct.unpack(">H", pdu[3:5])[0] - self.short, 0)
                            body = bytes([fn, 2 * count]) + b"\x00\x01" * count
                        else:  # writes: echo address and quantity
                            body = pdu[:5]
                        conn.sendall(struct.pack(">HHHB", tid, 0, len(body) + 1, unit) + body)
                except OSError:
                    pass

    def close(self):
        self.sock.close()


@pytest.mark.parametrize(
    "table, want",
    [
        (
            'type = "robotiq-2f"\ntransport = "tcp"\ntimeout = 0.5\n',
            "robotiq-2f: the status reply holds 2 register(s), not 3",
        ),
        ('type = "onrobot-rg"\ntimeout = 0.5\n', "the status reply is [1], not 2 registers"),
    ],
)
def test_a_gripper_peer_answering_too_few_registers_is_one_line(tmp_path, table, want):
    peer = ShortReplyPeer(short=1)
    try:
        cfg = tmp_path / "cell.toml"
        cfg.write_text(f'[cell]\nname = "bench"\n[gripper]\n{table}host = "127.0.0.1"\nport = {peer.port}\n')
        c = targo("drivers", "check", "--cell", cfg, "--json")
        p = targo("run-trial", "--cell", cfg, "--logs", tmp_path / "logs", "--no-record")
    finally:
        peer.close()
    assert c.returncode == 3 and "Traceback" not in c.stderr, c.stderr
    (gripper,) = [r for r in json.loads(c.stdout) if r["kind"] == "gripper"]
    assert not gripper["ok"] and want in gripper["detail"], gripper
    assert p.returncode == 3 and "Traceback" not in p.stderr, p.stderr
    assert want in p.stderr and not (tmp_path / "logs" / "default").exists()
