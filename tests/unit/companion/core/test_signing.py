"""MAVLink 2 signing: key files, and what a signed parser accepts and refuses."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
import pytest
from pymavlink.dialects.v20 import common as mav

from companion.core.errors import ConfigError
from companion.core.signing import KEY_BYTES, enable_signing, is_signature_reject, load_signing_key

KEY = bytes(range(KEY_BYTES))
OTHER = bytes(reversed(range(KEY_BYTES)))


def _key_file(tmp_path: Path, content: bytes, mode: int = 0o600) -> Path:
    p = tmp_path / "key"
    p.write_bytes(content)
    os.chmod(p, mode)
    return p


def test_key_file_raw_or_hex(tmp_path: Path) -> None:
    assert load_signing_key(_key_file(tmp_path, KEY)) == KEY
    assert load_signing_key(_key_file(tmp_path, KEY.hex().encode() + b"\n")) == KEY
    assert load_signing_key(_key_file(tmp_path, KEY.hex().upper().encode(), 0o640)) == KEY


@pytest.mark.parametrize("content, mode, match", [
    (KEY, 0o644, "world-readable"),
    (KEY[:16], 0o600, "32-byte key"),
    (b"zz" * 32, 0o600, "32-byte key"),
    (KEY + b"x", 0o600, "32-byte key"),
])
def test_bad_key_files_are_refused(tmp_path: Path, content: bytes, mode: int, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        load_signing_key(_key_file(tmp_path, content, mode), "--signing-key")


def test_missing_key_file_names_the_flag(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--signing-key: cannot read"):
        load_signing_key(tmp_path / "nope", "--signing-key")


def _packer(key: bytes | None, sysid: int = 255, now_s: float = 1.8e9) -> mav.MAVLink:
    m = mav.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if key is not None:
        enable_signing(m, key, sign_outgoing=True, now_s=now_s)
    return m


def _parser(now_s: float = 1.8e9) -> mav.MAVLink:
    m = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    m.robust_parsing = True
    enable_signing(m, KEY, sign_outgoing=False, now_s=now_s)
    return m


def _arm(packer: mav.MAVLink) -> bytes:
    return packer.command_long_encode(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(packer)


def _parse(parser: mav.MAVLink, buf: bytes) -> list:
    return parser.parse_buffer(buf) or []


def _types(msgs: list) -> list[str]:
    return [m.get_type() for m in msgs]


def test_signed_frames_pass_and_unsigned_or_forged_commands_do_not() -> None:
    parser = _parser()
    assert _types(_parse(parser, _arm(_packer(KEY)))) == ["COMMAND_LONG"]
    bad = _parse(parser, _arm(_packer(None)))
    assert _types(bad) == ["BAD_DATA"] and is_signature_reject(str(bad[0].reason))
    assert _types(_parse(parser, _arm(_packer(OTHER, sysid=77)))) == ["BAD_DATA"]
    # HEARTBEAT may stay unsigned, as on PX4
    p = _packer(None)
    hb = p.heartbeat_encode(6, 8, 0, 0, 4).pack(p)
    assert _types(_parse(parser, hb)) == ["HEARTBEAT"]


def test_a_replayed_or_stale_frame_is_refused() -> None:
    parser = _parser()
    packer = _packer(KEY)
    frame = _arm(packer)
    assert _types(_parse(parser, frame)) == ["COMMAND_LONG"]
    assert _types(_parse(parser, frame)) == ["BAD_DATA"]          # the same bytes again
    assert _types(_parse(parser, _arm(packer))) == ["COMMAND_LONG"]  # a fresh one still passes
    # a recording from a new stream two minutes old is refused
    old = _packer(KEY, sysid=42, now_s=1.8e9 - 120.0)
    assert _types(_parse(parser, _arm(old))) == ["BAD_DATA"]


def test_a_forged_future_timestamp_does_not_lock_out_the_real_sender() -> None:
    parser = _parser()
    real = _packer(KEY)
    assert _types(_parse(parser, _arm(real))) == ["COMMAND_LONG"]
    # an attacker without the key sends on the same stream (ids, link 0) a far-future timestamp
    forger = _packer(OTHER, now_s=1.8e9 + 3600.0)
    assert _types(_parse(parser, _arm(forger))) == ["BAD_DATA"]
    # pymavlink alone would now refuse the real sender as "replayed"; ours does not
    assert _types(_parse(parser, _arm(real))) == ["COMMAND_LONG"]


def test_enable_signing_refuses_a_wrong_key_length() -> None:
    with pytest.raises(ConfigError, match="32 bytes"):
        enable_signing(mav.MAVLink(None), b"short", sign_outgoing=True)
