"""A stand-in Go1 on 127.0.0.1 for the link's benches and tests: a UDP socket that answers every command."""

import socket
import threading
import time

from dynaflow_drake.hardware import codec
from dynaflow_drake.hardware.config import Go1Hardware

LOOPBACK = "127.0.0.1"


class LoopbackRobot:
    """Answers each datagram with `state_packet` while `replying` is set and records (arrival time, datagram).

    A context manager: entering starts the serving thread, leaving stops it and closes the socket.
    """

    def __init__(self, state_packet: bytes, poll_s: float = 0.01):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOPBACK, 0))
        self.sock.settimeout(poll_s)
        self.state_packet = state_packet
        self.received: list[tuple[float, bytes]] = []
        self.replying = threading.Event()
        self.replying.set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def hw(self, **kw) -> Go1Hardware:
        """A link config for this robot: a free local port; other keys as given."""
        return Go1Hardware(robot_ip=LOOPBACK, robot_port=self.port, local_port=0, **kw)

    def commands(self) -> list[codec.LowCmd]:
        """The commands received so far, decoded."""
        return [codec.decode_low_cmd(d) for _, d in list(self.received)]

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.sock.close()

    def _serve(self):
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(4096)
            except (socket.timeout, OSError):
                continue
            self.received.append((time.monotonic(), data))
            if self.replying.is_set():
                self.sock.sendto(self.state_packet, peer)
