"""UDP MAVLink endpoints named as pymavlink/MAVProxy name them, and signing keys from files.

``udpout:HOST:PORT`` sends to HOST:PORT from an ephemeral port and receives the replies there
(PX4 SITL's offboard link to 14540); ``udpin:HOST:PORT`` binds HOST:PORT and answers whoever
sent last (what a ground station or companion computer does). One datagram per frame.
"""
from __future__ import annotations

import hashlib
import socket
from pathlib import Path

__all__ = ["UdpLink", "parse_endpoint", "read_signing_key"]


def parse_endpoint(spec: str) -> tuple[str, str, int]:
    """``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` -> (mode, host, port); anything else is a ValueError."""
    parts = spec.split(":")
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout"):
        raise ValueError(f"endpoint {spec!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    mode, host, port_s = parts
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"endpoint {spec!r}: port {port_s!r} is not a number") from None
    if not (0 < port < 65536 or (port == 0 and mode == "udpin")):  # udpin:HOST:0 = any free port
        raise ValueError(f"endpoint {spec!r}: port {port} outside 1..65535")
    if not host:
        raise ValueError(f"endpoint {spec!r}: empty host")
    return mode, host, port


class UdpLink:
    """A non-blocking UDP socket speaking whole MAVLink frames."""

    def __init__(self, spec: str) -> None:
        self.spec = spec
        self.mode, host, port = parse_endpoint(spec)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        if self.mode == "udpin":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                self.sock.bind((host, port))
            except OSError as e:
                raise ValueError(f"endpoint {spec!r}: cannot listen ({e.strerror})") from None
            self.peer: tuple[str, int] | None = None
        else:
            self.sock.bind(("0.0.0.0" if host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
            self.peer = (host, port)
        self.sock.setblocking(False)
        self.sent = self.received = self.send_errors = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, frame: bytes) -> bool:
        """Send one frame to the peer; False (and counted) when there is none yet or the OS refuses."""
        if self.peer is None:
            return False
        try:
            self.sock.sendto(frame, self.peer)
        except OSError:  # ECONNREFUSED from a closed peer port, buffer full: a lost datagram
            self.send_errors += 1
            return False
        self.sent += 1
        return True

    def recv_all(self, limit: int = 4096) -> list[bytes]:
        """Every datagram waiting now (an udpin link learns its peer from them)."""
        out = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable reported on a connected-style socket
                continue
            if self.mode == "udpin":
                self.peer = addr
            out.append(data)
        self.received += len(out)
        return out

    def close(self) -> None:
        self.sock.close()


def read_signing_key(path: str | Path) -> bytes:
    """A MAVLink 2 signing secret from a file: 64 hex digits, 32 raw bytes, or a passphrase
    (its SHA-256, as MAVProxy's ``signing setup PASSPHRASE`` derives the key)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ValueError(f"signing key {p}: {e.strerror}") from None
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(raw) == 32:
        return raw
    if not text:
        raise ValueError(f"signing key {p}: empty file")
    return hashlib.sha256(text).digest()


def free_udp_ports(n: int, host: str = "127.0.0.1") -> list[int]:
    """``n`` distinct UDP ports free on ``host`` right now (for tests and benchmarks on loopback)."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind((host, 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()
