"""Any exception out of a driver or plugin is a driver failure: one line naming the driver and the cause,
exit 3; mid-trial an aborted row, the JSON still printed; decoders check the replies' lengths."""

import csv
import json

import pytest
from conftest import plugin_site, targo

from targo.core.errors import DriverError


@pytest.fixture
def plugins(tmp_path):
    _, env = plugin_site(
        tmp_path,
        "raising-driver",
        "gripper.raising = raising_driver:RaisingGripper\narm.bad-constructor = raising_driver:BadConstructorArm\n"
        "camera.not-a-class = raising_driver:NOT_A_CLASS\n",
    )
    return tmp_path, env


@pytest.mark.parametrize(
    "call, at, error, trial",
    [("grasp", 1, "IndexError", 1), ("open", 3, "ValueError", 1), ("activate", 2, "RuntimeError", 2)],
)
def test_a_plugin_raising_mid_trial_is_an_aborted_row_and_exit_3(plugins, call, at, error, trial):
    tmp_path, env = plugins
    cfg = tmp_path / "cell.toml"
    cfg.write_text(f'[gripper]\ntype = "raising"\nraise_in = "{call}"\nat = {at}\nerror = "{error}"\n')
    p = targo(
        "run-trial",
        "--cell",
        cfg,
        "--trials",
        "2",
        "--seed",
        "5",
        "--logs",
        tmp_path / "logs",
        "--json",
        "--no-record",
        env=env,
    )
    assert p.returncode == 3, p.stderr
    assert "Traceback" not in p.stderr
    out = json.loads(p.stdout)  # --json intact
    with open(tmp_path / "logs" / "default" / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    last = rows[-1]
    assert out["rows"][-1]["trial_id"] == last["trial_id"] and len(rows) == trial
    assert last["outcome"] == "aborted"
    assert f"gripper driver 'raising' ({call}): {error}" in last["failure_reason"], last["failure_reason"]


def test_a_plugin_failing_to_build_or_connect_is_one_line(plugins):
    tmp_path, env = plugins
    for table, want in [
        (
            '[arm]\ntype = "bad-constructor"\n',
            "arm driver 'bad-constructor' (constructor): ValueError: calibration table missing",
        ),
        ('[camera]\ntype = "not-a-class"\n', "camera driver 'not-a-class' is a int, not a class"),
        (
            '[gripper]\ntype = "raising"\nraise_in = "connect"\nerror = "KeyError"\n',
            "gripper driver 'raising' (connect): KeyError",
        ),
    ]:
        cfg = tmp_path / "cell.toml"
        cfg.write_text(table)
        p = targo("run-trial", "--cell", cfg, "--logs", tmp_path / "logs", env=env)
        assert p.returncode in (2, 3) and "Traceback" not in p.stderr, p.stderr
        (line,) = [x for x in p.stderr.splitlines() if x.startswith("targo: error:")]
        assert want in line, line
        assert not (tmp_path / "logs" / "default").exists()  # nothing was written
        c = targo("drivers", "check", "--cell", cfg, "--json", env=env)
        assert "Traceback" not in c.stderr
        if "not a class" in want:  # no driver to check: the config itself is refused, before any device
            assert c.returncode == 2 and want in c.stderr, c.stderr
            continue
        assert c.returncode == 3
        failed = [r for r in json.loads(c.stdout) if not r["ok"]]
        assert any(want in r["detail"] for r in failed), failed


def test_decoders_check_the_reply_length():
    from targo.drivers.robotiq import decode_status

    assert decode_status([0x3100, 0x0000, 0x0000]).activated  # a well-formed reply
    for regs in ([0x3100, 0x0000], [0x3100, 0, 0, 0], [0x3100, -1, 0], [0x3100, 0x10000, 0]):
        with pytest.raises(DriverError, match="robotiq-2f: the status reply"):
            decode_status(regs)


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
