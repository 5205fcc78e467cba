"""MAVLink2 signing: keys from files and environment variables (hex or passphrase, never shown), and a
vehicle endpoint that requires signing: it rejects an unsigned upload, accepts a signed one,
rejects another key and replayed (duplicated) messages."""

from __future__ import annotations

import hashlib

import pytest
from rendezvous.mav.gcs.compare import compare_missions
from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.gcs.transfer import DiscoveryError, MissionTimeout, TransferTiming
from rendezvous.mav.links import parse_link
from rendezvous.mav.missions.items import MissionItem
from rendezvous.mav.signing import (
    SigningKey,
    SigningKeyError,
    key_from_passphrase,
    key_from_text,
    load_signing_key,
)

from rendezvous.testing.relay import LossyRelay
from rendezvous.testing.standalone import StandaloneFleet

HEX = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff"
PASSPHRASE = "correct horse battery staple"
FAST = TransferTiming(timeout=0.2, item_timeout=0.05, retries=3)


def mission(n):
    return [MissionItem(seq=k, frame=6, command=16, current=int(k == 0), x=473977420 + 500 * k,
                        y=85455940, z=100.0) for k in range(n)]


def test_hex_and_passphrase_keys(tmp_path, monkeypatch):
    f = tmp_path / "key"
    f.write_text(f"  {HEX.upper()}\n")
    k = load_signing_key(file=f)
    assert k.secret == bytes.fromhex(HEX) and k.kind == "hex"
    f.write_text(PASSPHRASE + "\n")
    k = load_signing_key(file=f)
    assert k.secret == hashlib.sha256(PASSPHRASE.encode()).digest() and k.kind == "passphrase"
    assert key_from_passphrase(PASSPHRASE).secret == k.secret  # MAVProxy's `signing setup PASSPHRASE`
    monkeypatch.setenv("RV_KEY", HEX)
    k = load_signing_key(env="RV_KEY")
    assert k.secret == bytes.fromhex(HEX) and k.source == "environment variable RV_KEY"
    assert load_signing_key() is None


def test_the_key_is_never_shown(tmp_path, monkeypatch):
    monkeypatch.setenv("RV_KEY", PASSPHRASE)
    k = load_signing_key(env="RV_KEY")
    for text in (repr(k), str(k), f"{k}", repr([k])):
        assert PASSPHRASE not in text and k.secret.hex() not in text and "horse" not in text
    assert repr(k) == "SigningKey(from environment variable RV_KEY, passphrase)"


def test_key_errors(tmp_path, monkeypatch):
    with pytest.raises(SigningKeyError, match="no such signing key file"):
        load_signing_key(file=tmp_path / "missing")
    empty = tmp_path / "empty"
    empty.write_text("   \n")
    with pytest.raises(SigningKeyError, match="empty signing key"):
        load_signing_key(file=empty)
    monkeypatch.delenv("RV_NOPE", raising=False)
    with pytest.raises(SigningKeyError, match="environment variable RV_NOPE: not set"):
        load_signing_key(env="RV_NOPE")
    with pytest.raises(SigningKeyError, match="not both"):
        load_signing_key(file=empty, env="RV_NOPE")
    binary = tmp_path / "binary"
    binary.write_bytes(b"\xff\xfe\x00\x01" * 8)
    with pytest.raises(SigningKeyError, match="not text") as exc:
        load_signing_key(file=binary)
    assert str(binary) in str(exc.value)
    with pytest.raises(ValueError):
        SigningKey(b"short")


@pytest.fixture
def signed_fleet():
    key = key_from_text(HEX, "test")
    with StandaloneFleet.create(1, signing_key=key, require_signing=True, max_seconds=60) as fleet:
        yield fleet, key


def test_vehicle_requiring_signing_rejects_unsigned_and_accepts_signed(signed_fleet):
    fleet, key = signed_fleet
    ep = fleet.endpoint(1)
    previous = mission(3)
    ep.missions.load(previous)
    unsigned = MavlinkLink(parse_link(ep.connection)).open()
    try:
        s = PymavlinkSession(unsigned, 1, timing=FAST)
        s.connect(5)  # its HEARTBEATs are signed, an unsigned ground station still reads them
        with pytest.raises(MissionTimeout):
            s.upload(mission(8))
        assert ep.missions.items() == previous
        assert ep.stats.rejected > 0 and "MISSION_COUNT" not in ep.stats.received
    finally:
        unsigned.close()
    signed = MavlinkLink(parse_link(ep.connection), signing=key).open()
    try:
        s = PymavlinkSession(signed, 1)
        s.connect(5)
        items = mission(8)
        s.upload(items)
        assert compare_missions(items, ep.missions.items()) == []
        assert compare_missions(items, s.download()) == []
        assert signed.conn.mav.signing.goodsig_count > 0
    finally:
        signed.close()


def test_another_key_is_rejected_both_ways(signed_fleet):
    fleet, _ = signed_fleet
    ep = fleet.endpoint(1)
    wrong = key_from_passphrase("not the key")
    link = MavlinkLink(parse_link(ep.connection), signing=wrong).open()
    try:
        with pytest.raises(DiscoveryError, match="failed the signature check"):
            PymavlinkSession(link, 1).connect(1.5)
        assert ep.stats.rejected > 0 and ep.missions.items() == []
    finally:
        link.close()


def test_replayed_messages_are_rejected(signed_fleet):
    fleet, key = signed_fleet
    ep = fleet.endpoint(1)
    with LossyRelay(("127.0.0.1", ep.port), duplicate=1.0, max_seconds=60) as relay:  # every datagram twice
        link = MavlinkLink(parse_link(relay.connection), signing=key).open()
        try:
            s = PymavlinkSession(link, 1)
            s.connect(5)
            items = mission(10)
            s.upload(items)
            assert compare_missions(items, ep.missions.items()) == []
            # each copy after the first carries an old timestamp: the vehicle drops it
            assert ep.stats.rejected >= 10
            assert ep.missions.stats.out_of_sequence == 0
        finally:
            link.close()


def test_signing_optional_accepts_both():
    key = key_from_text(HEX)
    with StandaloneFleet.create(1, signing_key=key, require_signing=False, max_seconds=30) as fleet:
        ep = fleet.endpoint(1)
        link = MavlinkLink(parse_link(ep.connection)).open()
        try:
            s = PymavlinkSession(link, 1)
            s.connect(5)
            s.upload(mission(4))
            assert len(ep.missions.items()) == 4
        finally:
            link.close()
