import pytest

from robots.mit_protocol import (
    ENTER_MOTOR_MODE,
    MitCommand,
    MitFrameError,
    MitRanges,
    MitState,
    pack_command,
    pack_state,
    resolution,
    unpack_command,
    unpack_state,
)

R = MitRanges()


def test_command_round_trip_within_one_step():
    cmd = MitCommand(p=1.234, v=-3.5, kp=42.0, kd=1.1, t_ff=-2.0)
    frame = pack_command(cmd, R)
    assert len(frame) == 8
    back = unpack_command(frame, R)
    res = resolution(R)
    for f in ("p", "v", "kp", "kd", "t_ff"):
        assert abs(getattr(back, f) - getattr(cmd, f)) <= getattr(res, f) / 2 + 1e-12, f


def test_known_bit_layout():
    # extremes of every field: p max -> 0xFFFF, v min -> 0x000, kp max -> 0xFFF, kd 0 -> 0x000, t max -> 0xFFF
    frame = pack_command(MitCommand(R.p_max, -R.v_max, R.kp_max, 0.0, R.t_max), R)
    assert frame == bytes([0xFF, 0xFF, 0x00, 0x0F, 0xFF, 0x00, 0x0F, 0xFF])


def test_out_of_range_saturates_and_nan_raises():
    assert unpack_command(pack_command(MitCommand(p=99.0), R), R).p == pytest.approx(R.p_max)
    with pytest.raises(MitFrameError, match="non-finite"):
        pack_command(MitCommand(p=float("nan")), R)


def test_state_round_trip_six_and_eight_bytes():
    s = MitState(7, -0.5, 2.0, 1.5)
    six = pack_state(s, R)
    assert len(six) == 6 and six[0] == 7
    back = unpack_state(six, R)
    assert back.temperature_c is None and back.p == pytest.approx(-0.5, abs=resolution(R).p)
    eight = unpack_state(pack_state(MitState(7, 0.0, 0.0, 0.0, 35.0, 3), R), R)
    assert (eight.temperature_c, eight.error_code) == (35.0, 3)


def test_bad_frames_named():
    with pytest.raises(MitFrameError, match="6 or 8 bytes"):
        unpack_state(b"\x01\x02", R)
    with pytest.raises(MitFrameError, match="enter"):
        unpack_command(ENTER_MOTOR_MODE, R)
    with pytest.raises(ValueError, match="kp_max"):
        MitRanges(kp_max=0)
