"""
A client of the Foxglove WebSocket protocol, as the Foxglove app is one: for tests and the bench.

It connects (subprotocol ``foxglove.sdk.v1``), takes the server's channels from
its ``advertise`` messages, subscribes to every one and keeps what arrives
(:class:`LiveClient`). ``python -m rov_depth_control.live.client ws://HOST:PORT``
runs it until SIGINT or ``--seconds``, then prints per topic how many messages
it received as JSON (``rov-depth bench --live`` runs it so).
"""

from __future__ import annotations

import argparse
import json
import signal
import struct
import sys
import threading
import time
from typing import Dict, List, Optional, Sequence, Tuple

SUBPROTOCOL = 'foxglove.sdk.v1'
# Binary opcode of a server's message on a subscription: u32 subscription id, u64 log time.
MESSAGE_DATA = 0x01
_MESSAGE_HEAD = struct.Struct('<BIQ')


class LiveClient:
    """
    Subscribes to every channel of a live server; keeps, per topic, (log time, bytes).

    ``keep=False`` counts the messages only (the bench: no memory growth).
    """

    def __init__(self, url: str, keep: bool = True):
        self.url = url
        self.keep = keep
        self.channels: Dict[int, dict] = {}  # channel id -> its advertisement
        self.messages: Dict[str, List[Tuple[int, bytes]]] = {}
        self.counts: Dict[str, int] = {}
        self.subscribed = threading.Event()  # set once every advertised channel is
        self._topic_of: Dict[int, str] = {}  # subscription id -> topic
        self._connection = self._ws = None
        self._stop = threading.Event()

    def connect(self, timeout: float = 30.0) -> 'LiveClient':
        """Connect, retrying until the server listens (it starts with its node)."""
        from websockets.exceptions import WebSocketException
        from websockets.sync.client import connect

        deadline = time.monotonic() + timeout
        while True:
            try:
                self._connection = connect(self.url, subprotocols=[SUBPROTOCOL],
                                           open_timeout=5, max_size=None)
                self._ws = self._connection.__enter__()  # websockets' form; close() exits
                return self
            except (OSError, WebSocketException):  # not listening yet, or a server stopping
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    def _subscribe(self, advertised: Sequence[dict]) -> None:
        subs = []
        for ch in advertised:
            self.channels[ch['id']] = ch
            sub_id = len(self._topic_of) + 1
            self._topic_of[sub_id] = ch['topic']
            subs.append({'id': sub_id, 'channelId': ch['id']})
        self._ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
        self.subscribed.set()

    def receive(self, seconds: Optional[float] = None) -> None:
        """Take what the server sends until ``seconds`` pass, :meth:`stop`, or it closes."""
        from websockets.exceptions import ConnectionClosed

        end = None if seconds is None else time.monotonic() + seconds
        while not self._stop.is_set() and (end is None or time.monotonic() < end):
            try:
                frame = self._ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return
            if isinstance(frame, str):
                doc = json.loads(frame)
                if doc.get('op') == 'advertise':
                    self._subscribe(doc['channels'])
            elif frame and frame[0] == MESSAGE_DATA:
                _, sub_id, log_time = _MESSAGE_HEAD.unpack_from(frame)
                topic = self._topic_of.get(sub_id, '?')
                self.counts[topic] = self.counts.get(topic, 0) + 1
                if self.keep:
                    self.messages.setdefault(topic, []).append(
                        (log_time, frame[_MESSAGE_HEAD.size:]))

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        if self._connection is not None:
            self._connection.__exit__(None, None, None)
            self._connection = self._ws = None


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m rov_depth_control.live.client',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('url', help='ws://HOST:PORT of the live server')
    parser.add_argument('--seconds', type=float, default=None,
                        help='stop after this long (default: at SIGINT or SIGTERM)')
    parser.add_argument('--timeout', type=float, default=30.0,
                        help='seconds to wait for the server to listen')
    args = parser.parse_args(argv)
    client = LiveClient(args.url, keep=False)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: client.stop())
    client.connect(args.timeout)
    waiter = threading.Thread(target=lambda: client.subscribed.wait() and print(
        f'subscribed to {len(client.channels)} channels', flush=True), daemon=True)
    waiter.start()
    try:
        client.receive(args.seconds)
    finally:
        client.close()
    print(json.dumps({'received': client.counts}, sort_keys=True), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
