"""Authentication of the messages this project defines on Zenoh (not the vendors' protocols).

Every lockstep request and reply and every free-running sample carries a 16-byte tag, a keyed
BLAKE2b (RFC 7693 in keyed mode, a MAC) of all its bytes before the tag, under the key of the
session that set the component up:

- **The session key** comes from an ephemeral X25519 exchange (RFC 7748) carried in SETUP:
  the master sends its public key and a nonce, the server answers with its own; both derive,
  with HKDF-SHA256 (RFC 5869) over the shared secret, the session id, both public keys and
  nonces, one key per direction (master to server, server to master). A participant that only
  reads the link, or joins it after setup, cannot compute it: with the session id alone it can
  neither inject a request, nor replay one (sequence numbers), nor answer for the server.
- **A shared key file** (``formation serve --key-file``, ``key_file`` in the master's remote
  table): mixed into the derivation as HKDF's salt, and the key of the messages before the
  exchange (DESCRIBE, SETUP). Only a holder of the file can set a component up, and the master
  knows the server that answers holds it too: the exchange is authenticated. Without it the
  exchange is anonymous, and a participant present at setup could answer in the server's
  place; the master then sees two servers answer and stops (:mod:`bridges.zenoh`).

A message whose CRC-32C (:mod:`bridges.integrity`) holds but whose tag does not was made by
someone without the key (a random error that keeps a CRC-32C and breaks a 128-bit tag has a
chance of 2**-32): it is refused and counted ``forged``, and the run stops with one line that
names the link. The key is never on a command line, in a log or in a result.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
from pathlib import Path

from .integrity import Corrupt, seal, unseal

TAG_SIZE = 16  # bytes of every tag (128 bits)
KEY_BYTES = (16, 64)  # a key file's key: 128 to 512 bits
_INFO = b"formation-cosim zenoh v4"


class Forged(ValueError):
    """A message whose tag does not match: made without the session's key."""

    counter = "forged"


def tag(key: bytes, body) -> bytes:
    """The tag of ``body`` under ``key`` (b"": no key yet, an unkeyed hash that proves nothing)."""
    return hashlib.blake2b(body, key=key, digest_size=TAG_SIZE).digest()


def check(key: bytes, body, got) -> None:
    """Raises :class:`Forged` unless ``got`` is the tag of ``body`` under ``key``."""
    if not hmac.compare_digest(tag(key, body), bytes(got)):
        raise Forged(f"the authentication tag does not match ({len(body)} bytes)")


def _hkdf(ikm: bytes, salt: bytes, info: bytes, n: int) -> bytes:
    """HKDF-SHA256 (RFC 5869): ``n`` bytes of key from ``ikm``."""
    prk = hmac.digest(salt or bytes(32), ikm, "sha256")
    out, block = b"", b""
    for i in range(1, -(-n // 32) + 1):
        block = hmac.digest(prk, block + info + bytes([i]), "sha256")
        out += block
    return out[:n]


def setup_key(psk: bytes | None) -> bytes:
    """The key of DESCRIBE and SETUP: from the shared key file, or b"" without one."""
    return _hkdf(psk, b"", _INFO + b" setup", 32) if psk else b""


def bus_key(psk: bytes | None, key_expr: str) -> bytes:
    """The key of the samples of the CAN bus over Zenoh under ``key_expr`` (a tag made for one
    bus is not valid on another): from the shared key file, or b"" without one."""
    return _hkdf(psk, b"", b"formation-cosim zcan v4 " + key_expr.encode(), 32) if psk else b""


def sign(body: bytes, key: bytes) -> bytes:
    """``body``, its tag under ``key`` and the CRC-32C of both (:mod:`bridges.integrity`)."""
    return seal(body + tag(key, body))


def verify(buf: bytes, key: bytes) -> memoryview:
    """The body of a signed message; raises :class:`bridges.integrity.Corrupt` (checksum) or
    :class:`Forged` (tag)."""
    body = unseal(buf)
    if len(body) < TAG_SIZE:
        raise Corrupt(f"{len(body)} bytes, shorter than the {TAG_SIZE}-byte tag")
    check(key, body[:-TAG_SIZE], body[-TAG_SIZE:])
    return body[:-TAG_SIZE]


class Exchange:
    """One side of the X25519 exchange of a SETUP: ``offer()`` goes into the request or the
    reply, ``keys(peer_offer)`` derives (key to send with, key to receive with)."""

    def __init__(self, psk: bytes | None = None):
        from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey

        self._private = X25519PrivateKey.generate()
        self.public = self._private.public_key().public_bytes_raw()
        self.nonce = secrets.token_bytes(16)
        self.psk = psk or b""

    def offer(self) -> dict:
        return {"x25519": self.public.hex(), "nonce": self.nonce.hex()}

    def keys(self, peer: dict, session: int, master: bool) -> tuple[bytes, bytes]:
        """(send key, receive key), for the master (``master``) or the server."""
        from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PublicKey

        peer_public, peer_nonce = parse_offer(peer)
        shared = self._private.exchange(X25519PublicKey.from_public_bytes(peer_public))
        pub_m, pub_s = (self.public, peer_public) if master else (peer_public, self.public)
        nonce_m, nonce_s = (self.nonce, peer_nonce) if master else (peer_nonce, self.nonce)
        okm = _hkdf(shared, self.psk, _INFO + session.to_bytes(8, "little") + pub_m + pub_s + nonce_m + nonce_s, 64)
        to_server, to_master = okm[:32], okm[32:]
        return (to_server, to_master) if master else (to_master, to_server)


def parse_offer(offer) -> tuple[bytes, bytes]:
    """(public key, nonce) of an offer; ValueError if it is not one."""
    try:
        public, nonce = bytes.fromhex(offer["x25519"]), bytes.fromhex(offer["nonce"])
    except (TypeError, KeyError, ValueError, AttributeError):
        raise ValueError("no key exchange offer (x25519, nonce) in the setup") from None
    if len(public) != 32 or len(nonce) != 16:
        raise ValueError(f"key exchange offer of {len(public)}/{len(nonce)} bytes, expected 32/16")
    return public, nonce


def load_key(path, where: str, err=ValueError) -> bytes:
    """The key of a key file: hex digits (32 to 128 of them, whitespace ignored), a file that
    only its owner may read or write (as ssh demands of a private key); else ``err`` in one line
    naming the file."""
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text("ascii") if st.st_size <= 4096 else None
    except (OSError, UnicodeDecodeError) as exc:
        raise err(f"{where}: key file {p}: not readable ({getattr(exc, 'strerror', None) or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise err(f"{where}: key file {p}: not a regular file")
    if os.name == "posix" and st.st_mode & 0o077:
        raise err(f"{where}: key file {p}: readable or writable by others (mode {stat.S_IMODE(st.st_mode):o}): "
                  f"chmod 600 {p}")
    digits = "".join((text or "").split())
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        key = b""
    if not KEY_BYTES[0] <= len(key) <= KEY_BYTES[1] or len(digits) != 2 * len(key):
        raise err(f"{where}: key file {p}: expected {2 * KEY_BYTES[0]} to {2 * KEY_BYTES[1]} hex digits "
                  f"(formation keygen {p} writes one)")
    return key


def write_key(path, err=ValueError) -> Path:
    """A new key file of 256 random bits, readable by its owner only; never over an existing file."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise err(f"keygen: {p}: {exc.strerror}") from None
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(32) + "\n")
    return p
