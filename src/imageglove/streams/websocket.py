"""``--ws PORT``: the pose stream over WebSocket, one JSON text message per frame.

A WebSocket server (the ``websockets`` library) runs an asyncio event loop on a thread of its
own. :meth:`WebSocketSink.send`, called from the tracking thread, only puts the frame in a
one-slot hand-over box and wakes the loop (``loop.call_soon_threadsafe``); it never waits for
the network. The loop turns the newest frame into JSON once and puts it in every connected
client's own one-slot mailbox; each client has a task that sends whatever its mailbox holds
when its previous send has gone out. A client slower than the camera therefore always gets
the newest frame, and the frames it missed are counted in ``stats.dropped``; a client that
stops reading holds up nobody but itself.

Each message is exactly the frame's pose-stream line (docs/formats.md, "Pose stream"),
``io.posestream.encode_pose(pose)``, made on the server's thread: a receiver parses it the
way it parses a line of ``poses.jsonl``.

``stats.sent`` counts messages (one per client per frame it received) and
``stats.latency_ms`` has one sample per message: the frame's arrival to the moment the
message's bytes were written to the client's socket. With several clients there are
several samples per frame. Frames that arrive while no client is connected are neither
sent nor dropped.

Who may connect (``streams.access``): a handshake whose ``Host`` is not this server or whose
``Origin`` is another site's (any page open in the user's browser could otherwise read the
pose) is refused with 403; beyond ``max_clients`` connections with 503. A handshake must
finish within ``access.HANDSHAKE_TIMEOUT_S``, and a client that answers no ping for
``access.IDLE_TIMEOUT_S`` is disconnected. ``refused`` counts the refusals.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import threading
from collections.abc import Sequence
from typing import Any

from imageglove.errors import InputError
from imageglove.io.posestream import encode_pose
from imageglove.pose import HandPose
from imageglove.streams import LiveOutput, SinkStats
from imageglove.streams.access import (
    HANDSHAKE_TIMEOUT_S,
    IDLE_TIMEOUT_S,
    LISTEN_BACKLOG,
    MAX_CLIENTS,
    AccessPolicy,
)

#: Seconds the clients' closing handshakes may take in close() before their connections
#: are cut.
CLOSE_TIMEOUT_S = 1.0


class _Client:
    """One connection's mailbox: the newest message not yet sent, and a wake-up."""

    __slots__ = ("connection", "slot", "ready")

    def __init__(self, connection: Any) -> None:
        self.connection = connection
        self.slot: tuple[str, float] | None = None
        self.ready = asyncio.Event()


class WebSocketSink:
    """A :class:`~imageglove.streams.PoseSink` serving the pose stream on ``ws://host:port/``.

    Parameters
    ----------
    port : TCP port to listen on; 0 picks a free one (read it back from :attr:`port`)
    host : interface to bind; ``"127.0.0.1"`` (the default) serves this computer only,
        ``"0.0.0.0"`` every network the computer is on
    max_clients : most connections at once (open or still in their handshake); more are
        refused with 503
    allow_origins : browser origins allowed besides this server's own, exactly as sent
        (``"http://localhost:3000"``; ``"null"`` for a ``file://`` page)

    Raises
    ------
    InputError
        The port is in use or the host cannot be bound.
    """

    def __init__(
        self,
        port: int,
        *,
        host: str = "127.0.0.1",
        max_clients: int = MAX_CLIENTS,
        allow_origins: Sequence[str] = (),
    ) -> None:
        try:
            import websockets  # noqa: F401
        except ImportError:
            raise InputError("--ws needs the websockets package: pip install websockets") from None
        if max_clients < 1:
            raise InputError(f"--max-clients must be at least 1, got {max_clients}")
        self.host = host
        self.max_clients = int(max_clients)
        self.refused = 0
        self._allow_origins = tuple(allow_origins)
        self._policy: AccessPolicy | None = None
        self._open = 0  # TCP connections now open, handshaking or not (server thread only)
        self.stats = SinkStats("ws")
        self._clients: set[_Client] = set()
        self._pending: tuple[HandPose, float] | None = None
        self._pending_lock = threading.Lock()
        self._wake_scheduled = False
        self._closed = False
        self._loop = asyncio.new_event_loop()
        self._server: Any = None  # websockets Server, set on the server thread
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(
            target=self._run, args=(int(port),), name="imageglove-ws", daemon=True
        )
        self._thread.start()
        self._started.wait()
        if self._error is not None:
            self._thread.join()
            self._loop.close()
            self._closed = True
            exc = self._error
            if isinstance(exc, OSError) and exc.errno == errno.EADDRINUSE:
                raise InputError(f"port {port} is in use; pick another with --ws PORT") from None
            raise InputError(
                f"cannot serve WebSocket on {host}:{port} ({exc}); check --host and --ws"
            ) from None
        self.port: int = self._bound_port()

    def _bound_port(self) -> int:
        return int(self._server.sockets[0].getsockname()[1])

    @property
    def url(self) -> str:
        """Where a receiver on this computer connects."""
        host = {"": "127.0.0.1", "0.0.0.0": "127.0.0.1", "::": "::1"}.get(self.host, self.host)
        return f"ws://[{host}]:{self.port}/" if ":" in host else f"ws://{host}:{self.port}/"

    @property
    def clients(self) -> int:
        """How many receivers are connected now."""
        return len(self._clients)

    # ----------------------------------------------------------- tracking thread

    def send(self, out: LiveOutput) -> None:
        """Hand one frame over to the server's thread; returns at once."""
        if self._closed:
            return
        with self._pending_lock:
            if self._pending is not None and self._clients:
                # the loop has not even picked up the previous frame: every client misses it
                self.stats.dropped_one(len(self._clients))
            self._pending = (out.pose, out.arrival_s)
            if self._wake_scheduled:
                return
            self._wake_scheduled = True
        try:
            self._loop.call_soon_threadsafe(self._dispatch)
        except RuntimeError:  # the loop closed under us: close() is running
            pass

    def close(self) -> None:
        """Close every connection, stop the server and join its thread (idempotent)."""
        if self._closed:
            return
        self._closed = True
        fut = asyncio.run_coroutine_threadsafe(self._shutdown(), self._loop)
        fut.result()
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join()
        self._loop.close()

    def __enter__(self) -> WebSocketSink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------- server thread

    def _run(self, port: int) -> None:
        from websockets.asyncio.server import ServerConnection, serve

        sink = self

        class CountedConnection(ServerConnection):
            """Counts TCP connections from accept to close, handshake included."""

            def connection_made(self, transport: asyncio.BaseTransport) -> None:
                sink._open += 1
                super().connection_made(transport)
                if sink._open > 2 * sink.max_clients:  # a flood: no time for a 503
                    sink.refused += 1
                    transport.abort()  # type: ignore[attr-defined]

            def connection_lost(self, exc: Exception | None) -> None:
                sink._open -= 1
                super().connection_lost(exc)

        async def start() -> Any:
            return await serve(
                self._handle,
                self.host,
                port,
                compression=None,
                close_timeout=CLOSE_TIMEOUT_S,
                process_request=self._admit,
                open_timeout=HANDSHAKE_TIMEOUT_S,
                ping_interval=IDLE_TIMEOUT_S / 2,
                ping_timeout=IDLE_TIMEOUT_S / 2,
                create_connection=CountedConnection,
                backlog=LISTEN_BACKLOG,
            )

        asyncio.set_event_loop(self._loop)
        try:
            self._server = self._loop.run_until_complete(start())
        except BaseException as exc:  # reported to the constructor's thread
            self._error = exc
            self._started.set()
            return
        self._policy = AccessPolicy(
            self.host, self._bound_port(), allow_origins=self._allow_origins
        )
        self._started.set()
        self._loop.run_forever()
        # stopped by close(): let cancelled tasks finish their clean-up
        pending = asyncio.all_tasks(self._loop)
        for task in pending:
            task.cancel()
        if pending:
            self._loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
        self._loop.run_until_complete(self._loop.shutdown_asyncgens())

    def _dispatch(self) -> None:
        with self._pending_lock:
            item, self._pending = self._pending, None
            self._wake_scheduled = False
        if item is None or not self._clients:
            return
        pose, arrival_s = item
        message = encode_pose(pose)
        for client in self._clients:
            if client.slot is not None:
                self.stats.dropped_one()
            client.slot = (message, arrival_s)
            client.ready.set()

    def _admit(self, connection: Any, request: Any) -> Any:
        """The handshake's checks: None lets it through, a response refuses it."""
        from http import HTTPStatus

        policy = self._policy
        hosts = request.headers.get_all("Host")
        origins = request.headers.get_all("Origin")
        refusal: tuple[HTTPStatus, str] | None = None
        if policy is None or len(hosts) != 1 or not policy.host_ok(hosts[0]):
            refusal = (HTTPStatus.FORBIDDEN, "Forbidden: unknown Host; connect to 127.0.0.1\n")
        elif len(origins) > 1 or not policy.origin_ok(origins[0] if origins else None):
            refusal = (
                HTTPStatus.FORBIDDEN,
                "Forbidden: a page of another origin may not read the pose stream\n",
            )
        elif self._open > self.max_clients:
            refusal = (HTTPStatus.SERVICE_UNAVAILABLE, "Too many clients; try again later\n")
        if refusal is None:
            return None
        self.refused += 1
        return connection.respond(*refusal)

    async def _handle(self, connection: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        client = _Client(connection)
        self._clients.add(client)
        pump = asyncio.create_task(self._pump(client, connection))
        try:
            # Read (and ignore) whatever the client sends, so that its closing handshake
            # is seen; the iteration ends when the connection closes.
            with contextlib.suppress(ConnectionClosed):
                async for _ in connection:
                    pass
        finally:
            self._clients.discard(client)
            pump.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await pump

    async def _pump(self, client: _Client, connection: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        while True:
            await client.ready.wait()
            client.ready.clear()
            item, client.slot = client.slot, None
            if item is None:
                continue
            message, arrival_s = item
            try:
                await connection.send(message)
            except ConnectionClosed:
                return
            self.stats.sent_one(arrival_s)

    async def _shutdown(self) -> None:
        # A client that stopped reading has a full socket: its closing handshake could never
        # be written, so cut it now; the others get a normal close (code 1001, going away).
        for client in list(self._clients):
            transport = client.connection.transport
            if transport.get_write_buffer_size() > 0:
                transport.abort()
        self._server.close()
        try:
            await asyncio.wait_for(self._server.wait_closed(), CLOSE_TIMEOUT_S)
        except asyncio.TimeoutError:
            for client in list(self._clients):
                client.connection.transport.abort()
            await self._server.wait_closed()
