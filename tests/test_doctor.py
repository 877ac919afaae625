import textwrap

from teleop.doctor import run_doctor
from teleop.station_link import generate_key
from workflows.teleop_cli import main


def test_doctor_reports_what_is_missing(tmp_path):
    generate_key(tmp_path / "op.key")
    (tmp_path / "rig.yaml").write_text(
        textwrap.dedent(
            """
        arms:
          left: {{ip: 127.0.0.1}}
        hands:
          right: {{driver: sharpa_sdk, serial: X1, sdk_module: no_such_sdk_module}}
          left: {{driver: can, channel: doctor_test, interface: virtual, motor_ids: [{}]}}
        link: {{key_file: op.key}}
    """.format(", ".join(str(i) for i in range(1, 23)))
        )
    )
    checks = {c.what: c for c in run_doctor(tmp_path / "rig.yaml", timeout_s=0.2)}
    assert checks["left arm RTDE at 127.0.0.1:30004"].status == "FAIL"  # nothing listens here
    assert (
        checks["right hand SDK"].status == "MISSING"
        and "no_such_sdk_module" in checks["right hand SDK"].detail
    )
    assert checks["left hand CAN virtual:doctor_test"].status == "ok"
    assert checks["operator link key"].status == "ok"
    assert main(["doctor", str(tmp_path / "rig.yaml"), "--timeout", "0.2"]) == 2


def test_doctor_bad_file_and_record_needs_rig_file(tmp_path, capsys):
    (tmp_path / "bad.yaml").write_text("arms: {middle: {ip: 1.2.3.4}}\n")
    [check] = run_doctor(tmp_path / "bad.yaml")
    assert check.status == "FAIL" and "middle" in check.detail
    assert main(["record", "--rig", "real", "--out", str(tmp_path / "o")]) == 2
    assert "--rig-file" in capsys.readouterr().err


def _serve_once(reply: bytes | None):
    """A TCP peer on 127.0.0.1 that reads the RTDE request and answers ``reply`` (None: stays silent)."""
    import socket
    import threading

    srv = socket.create_server(("127.0.0.1", 0))
    got: list[bytes] = []

    def run():
        conn, _ = srv.accept()
        with conn:
            got.append(conn.recv(16))
            if reply is not None:
                conn.sendall(reply)
            else:
                conn.recv(16)  # hold the connection open until the client gives up
        srv.close()

    threading.Thread(target=run, daemon=True).start()
    return srv.getsockname()[1], got


def test_rtde_check_needs_a_real_handshake_not_just_an_open_port():
    from teleop.doctor import rtde_handshake

    port, got = _serve_once(b"\x00\x04V\x01")  # size 4, 'V', accepted
    assert rtde_handshake("127.0.0.1", port, timeout=2.0) is None
    assert got == [b"\x00\x05V\x00\x02"]  # size 5, 'V', protocol version 2
    port, _ = _serve_once(None)  # something that accepts connections but is no UR controller
    err = rtde_handshake("127.0.0.1", port, timeout=0.3)
    assert err is not None and "no RTDE reply" in err
    port, _ = _serve_once(b"\x00\x04V\x00")
    assert "refused RTDE protocol version 2" in rtde_handshake("127.0.0.1", port, timeout=2.0)


def test_socketcan_queue_length_bitrate_and_link_are_checked(tmp_path):
    import json

    from teleop.doctor import socketcan_checks

    (tmp_path / "can0").mkdir()
    (tmp_path / "can0" / "tx_queue_len").write_text("10\n")
    link = [{"ifname": "can0", "flags": ["NOARP", "UP", "LOWER_UP"],
             "linkinfo": {"info_kind": "can", "info_data": {"bittiming": {"bitrate": 500000}}}}]  # fmt: skip
    checks = {c.what.split()[-1]: c for c in socketcan_checks("right", "can0", 1_000_000, tmp_path,
                                                               lambda ch: json.dumps(link))}  # fmt: skip
    assert checks["txqueuelen"].status == "WARN" and "txqueuelen 64" in checks["txqueuelen"].detail
    assert checks["bitrate"].status == "FAIL" and "500000" in checks["bitrate"].detail
    assert checks["link"].status == "ok"
    missing = socketcan_checks("right", "can9", 1_000_000, tmp_path, lambda ch: "")
    assert [c.status for c in missing] == ["MISSING"]
