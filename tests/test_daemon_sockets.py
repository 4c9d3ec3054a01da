"""The navigation socket's server on its own: a client that stops reading is dropped, one that leaves is counted as
gone, and neither stalls the broadcasts to the others."""

import socket
import time

from onboard.daemon.sockets import JsonLineServer


def _connect(server: JsonLineServer, path) -> socket.socket:
    client = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    client.connect(str(path))
    deadline = time.monotonic() + 2.0
    before = len(server.clients)
    while len(server.clients) == before:  # the daemon's loop would see the listener readable
        assert time.monotonic() < deadline
        server.on_readable(server.sock)
    return client


def test_a_slow_client_is_dropped_and_a_leaving_one_is_counted_apart(tmp_path):
    path = tmp_path / "nav.sock"
    server = JsonLineServer(path, max_buffer_bytes=64 * 1024)
    slow, reader, leaver = (_connect(server, path) for _ in range(3))
    try:
        leaver.close()
        for sock in list(server.clients):  # as the loop would: the leaver's read comes back empty
            server.on_readable(sock)
        reader.setblocking(False)
        received = 0
        for i in range(20_000):  # far more than the slow client's kernel buffer and our 64 KiB allow
            server.broadcast({"type": "nav", "i": i, "pad": "x" * 64})
            try:
                received += len(reader.recv(1 << 20))
            except BlockingIOError:
                pass
        assert server.stats() == {"clients": 1, "closed_clients": 1, "dropped_clients": 1, "bad_lines": 0}
        assert received > 1_000_000  # the reading client kept getting lines all along
    finally:
        for sock in (slow, reader):
            sock.close()
        server.close()
