"""Who may move the platform (docs/zenoh.md "Authority"), sans-I/O: no network, no clock.

One client at a time holds the platform: the one whose ``engage`` the loop granted. The loop's
:class:`Authority` is the source of truth: it issues a session (a number that only grows) and
an unguessable token at engage, and forgets them when the platform reaches ``safe`` or
``fault`` or the client is lost. The bridge keeps a mirror of it (:meth:`Authority.update`,
from the engage reply and from the loop's hand-off) and uses it to drop unauthorised pose
commands before they reach the loop; the loop then accepts only commands tagged with its
current session (:meth:`Authority.accepts_session`).

Rules (each returns a :class:`~motiond.edge.protocol.Rejection` with ``denied=True``, or None):
- a pose command on ``{prefix}/cmd/pose/<NAME>`` is accepted only when NAME holds the platform
  and the command carries the session's token; its ``seq`` is checked against that session's
  stream only (a rejected command never touches it), and a stream that used ``seq`` must keep
  using it;
- ``engage`` from a peer needs a client name; while a client holds the platform, only that
  client with its token may engage (resume) again;
- ``park`` from a peer needs the holder's token while a client holds the platform, unless
  ``park_by_any_peer`` (a network where Zenoh's access control admits only operators to
  ``srv/park``: config/lab.yaml);
- ``stop`` is anyone's (no rule here).
"""

from __future__ import annotations

import hmac
import secrets
from typing import Any

from motiond.config.schema import EnvelopeConfig
from motiond.edge.protocol import (
    PoseCommand,
    Rejection,
    VehicleCommand,
    decode_object,
    parse_pose_fields,
    parse_vehicle_fields,
)

#: bytes of randomness in a session token (22 URL-safe characters)
TOKEN_BYTES = 16


def _same(token: object, expected: str | None) -> bool:
    """Constant-time comparison of a peer's token with the session's."""
    if expected is None or not isinstance(token, str):
        return False
    return hmac.compare_digest(token.encode("utf-8", "replace"), expected.encode())


class Authority:
    """The holder of the platform, its session and token, and its command stream's ``seq``.

    ``holder``: the client name, or None for an in-process caller (a demo, a lockstep test)
    or when nobody holds it; ``held``: whether anyone holds it; ``session``: the number of
    the latest session (0 before the first). Not thread-safe: the bridge locks around it.
    """

    __slots__ = (
        "_issued",
        "_last_seq",
        "_seq_used",
        "holder",
        "park_by_any_peer",
        "session",
        "token",
    )

    def __init__(self, park_by_any_peer: bool = False) -> None:
        self.park_by_any_peer = park_by_any_peer
        self.session = 0
        self.holder: str | None = None
        self.token: str | None = None
        self._issued = 0
        self._last_seq: int | None = None
        self._seq_used = False

    @property
    def held(self) -> bool:
        """Whether a client (or an in-process caller) holds the platform now."""
        return self.token is not None

    def describe(self) -> str:
        """Who holds the platform, in words."""
        if not self.held:
            return "nobody"
        return f"client {self.holder!r}" if self.holder is not None else "the daemon itself"

    # -- the loop's side ------------------------------------------------------------------

    def issue(self, client: str | None) -> str:
        """A new session for ``client``: a new number, a new token, a new command stream."""
        self._issued = max(self._issued, self.session) + 1
        self._set(self._issued, client, secrets.token_urlsafe(TOKEN_BYTES))
        assert self.token is not None
        return self.token

    def release(self) -> None:
        """Forget the holder and its token (``safe``, ``fault``, the client lost)."""
        self.holder = None
        self.token = None

    def accepts_session(self, session: int) -> bool:
        """Whether a command accepted for ``session`` may move the platform now."""
        return self.held and session == self.session

    def engage_denied(self, client: str | None, token: object, remote: bool) -> Rejection | None:
        """None when ``client`` may engage now (``remote``: the request came over Zenoh)."""
        if remote and client is None:
            return Rejection(
                "engage needs a client name: a client that cannot be watched cannot hold "
                "the platform",
                {"field": "client"},
                denied=True,
            )
        if not self.held:
            return None
        if client == self.holder and (client is None or _same(token, self.token)):
            return None
        if client == self.holder:
            reason = (
                f"the platform is held by client {client!r}: engage again with that "
                "session's token (another peer cannot take over a name)"
            )
        else:
            reason = f"the platform is held by {self.describe()}: engage refused"
        return Rejection(reason, {"client": client, "holder": self.holder}, denied=True)

    def park_denied(self, token: object, remote: bool) -> Rejection | None:
        """None when a park with ``token`` (or none) may run now."""
        if not remote or self.park_by_any_peer or not self.held or _same(token, self.token):
            return None
        return Rejection(
            f"park refused: the platform is held by {self.describe()}; only it (with its "
            "session token) or an operator may park it; anyone may stop it",
            {"holder": self.holder},
            denied=True,
        )

    def identify_denied(self, token: object, remote: bool) -> Rejection | None:
        """None when an ``identify`` with ``token`` may run now: only the holder's session
        (in-process callers are trusted)."""
        if not remote or (self.held and _same(token, self.token)):
            return None
        if not self.held:
            reason = "identify refused: nobody holds the platform; engage first"
        else:
            reason = (
                f"identify refused: the platform is held by {self.describe()}; only it (with "
                "its session token) may run the identification maneuver"
            )
        return Rejection(reason, {"holder": self.holder}, denied=True)

    # -- the bridge's side ----------------------------------------------------------------

    def update(self, session: int, client: str | None, token: str | None) -> None:
        """The loop's word on ``session``: granted to ``client`` with ``token``, or ended
        (``token`` None). An older session's word never overrides a newer one."""
        if session > self.session:
            self._set(session, client, token)
        elif session == self.session and (token is None or token != self.token):
            if token is None:
                self.release()
            else:
                self._set(session, client, token)

    def decide(
        self, client: str, payload: bytes, received: float, envelope: EnvelopeConfig
    ) -> PoseCommand | Rejection:
        """A pose command that arrived on ``{prefix}/cmd/pose/<client>``: accepted (tagged with
        the session) or rejected. ``received``: ``time.monotonic()`` (s). Never raises."""
        data = decode_object(payload)
        if isinstance(data, Rejection):
            return data
        denied = self._denied(client, data)
        if denied is not None:
            return denied
        result = parse_pose_fields(
            data,
            received,
            envelope,
            self._last_seq,
            seq_required=self._seq_used,
            session=self.session,
        )
        if isinstance(result, PoseCommand) and result.seq is not None:
            self._last_seq = result.seq
            self._seq_used = True
        return result

    def decide_vehicle(
        self, client: str, payload: bytes, received: float
    ) -> VehicleCommand | Rejection:
        """A vehicle command that arrived on ``{prefix}/cmd/vehicle/<client>``: the rules of
        :meth:`decide` (holder, token, the session's one ``seq`` stream). Never raises."""
        data = decode_object(payload)
        if isinstance(data, Rejection):
            return data
        denied = self._denied(client, data)
        if denied is not None:
            return denied
        result = parse_vehicle_fields(
            data, received, self._last_seq, seq_required=self._seq_used, session=self.session
        )
        if isinstance(result, VehicleCommand) and result.seq is not None:
            self._last_seq = result.seq
            self._seq_used = True
        return result

    def _denied(self, client: str, data: dict[str, Any]) -> Rejection | None:
        """None when a command of ``client`` carrying ``data["token"]`` may be executed."""
        if not self.held:
            return Rejection(
                "nobody holds the platform: engage first", {"client": client}, denied=True
            )
        if client != self.holder:
            return Rejection(
                f"client {client!r} does not hold the platform ({self.describe()} does): "
                "its commands are not executed",
                {"client": client},
                denied=True,
            )
        if not _same(data.get("token"), self.token):
            what = "missing" if data.get("token") is None else "does not match the session"
            return Rejection(
                f"token {what}: only the session that engaged may command",
                {"client": client},
                denied=True,
            )
        return None

    def _set(self, session: int, client: str | None, token: str | None) -> None:
        self.session = session
        self.holder = client if token is not None else None
        self.token = token
        self._last_seq = None  # a new session starts a new command stream
        self._seq_used = False

    def snapshot(self) -> dict[str, Any]:
        """What ``status`` shows: the holder and the session number (never the token)."""
        return {"holder": self.holder, "held": self.held, "session": self.session}
