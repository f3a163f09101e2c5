"""What more than one benchmark needs. The benchmarks run as scripts (``python
bench/bench_x.py`` puts this folder first on ``sys.path``; ``sqgrasp bench`` does the same),
so they import this module as ``_common``."""

from __future__ import annotations

import socket


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago, for a server the benchmark starts.

    The socket is closed before the port is returned, so another process could take it in
    between; on a quiet loopback that does not happen in practice.
    """
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
