"""zenoh transport: one key expression per message kind, ``auv/<vehicle>/<topic>``.

Loopback only, by construction: multicast scouting is off, and the session either listens on
or connects to one explicit ``tcp/127.0.0.1:PORT`` endpoint (a peer without ``listen`` would
bind every interface). The listening side (the plant) runs as a peer; the others connect as
clients, which the peer routes between (two plain peers connected only to a hub would not see
each other). Publications are not delivered back to the publishing session.
"""
from __future__ import annotations

import json
import time
from typing import Any, Iterable

import zenoh

from .inbox import Inbox
from .transport import TransportConfig
from .wire import SPECS, Codec, key, spec_of

LOOPBACK = ("tcp/127.0.0.1:", "tcp/[::1]:")


def loopback_config(endpoint: str, listen: bool) -> zenoh.Config:
    if not endpoint.startswith(LOOPBACK):
        raise ValueError(f"zenoh endpoint must be on loopback (tcp/127.0.0.1:PORT), got {endpoint!r}")
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps("peer" if listen else "client"))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps([endpoint] if listen else []))
    c.insert_json5("connect/endpoints", json.dumps([] if listen else [endpoint]))
    return c


def open_session(endpoint: str, listen: bool, timeout_s: float = 10.0) -> zenoh.Session:
    """Open a loopback session; a client retries until the listener is up (bounded)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(loopback_config(endpoint, listen))
        except zenoh.ZError as exc:
            if listen or time.monotonic() > deadline:
                raise ConnectionError(f"zenoh: cannot {'listen on' if listen else 'connect to'} "
                                      f"{endpoint}: {exc}") from None
            time.sleep(0.1)


class ZenohTransport:
    def __init__(self, cfg: TransportConfig, subscribe: Iterable[str], inbox: Inbox) -> None:
        self.cfg = cfg
        self.inbox = inbox
        self.codec = Codec(cfg.vehicle, cfg.n_thr)
        self.session = open_session(cfg.endpoint, cfg.listen)
        self._pubs: dict[str, Any] = {}
        self._seq: dict[str, int] = {}
        self._subs = [self._subscribe(kind) for kind in subscribe]
        self._closed = False

    def _subscribe(self, kind: str):
        if kind not in SPECS:
            raise ValueError(f"unknown message kind {kind!r}")
        put = self.inbox.put

        def on_sample(sample: zenoh.Sample) -> None:      # zenoh's thread: never raise here
            try:
                put(kind, sample.payload.to_bytes())
            except Exception:
                self.inbox.reject(kind, "malformed")

        return self.session.declare_subscriber(key(self.cfg.vehicle, kind), on_sample)

    def publish(self, msg: Any) -> None:
        kind = spec_of(msg).kind
        pub = self._pubs.get(kind)
        if pub is None:
            pub = self._pubs[kind] = self.session.declare_publisher(
                key(self.cfg.vehicle, kind), allowed_destination=zenoh.Locality.REMOTE,
                congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        seq = self._seq.get(kind, 0) + 1
        self._seq[kind] = seq
        pub.put(self.codec.encode(msg, seq))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for s in self._subs:
            s.undeclare()
        for p in self._pubs.values():
            p.undeclare()
        self.session.close()
