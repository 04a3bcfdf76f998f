"""``dogma-bench leaderboard serve``: the site, built into a temporary folder, on 127.0.0.1 only."""

from __future__ import annotations

import functools
import http.server
import tempfile
from pathlib import Path

from dogma_bench.errors import DogmaBenchError
from dogma_bench.leaderboard.site import build_site

__all__ = ["check_board", "serve_site"]


def check_board(board: Path) -> None:
    """A clear error for a leaderboard folder that is not there."""
    if not Path(board).is_dir():
        raise DogmaBenchError(f"there is no leaderboard folder {str(board)!r}; "
                              "pass --board with the folder that holds entries/")


class _Handler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # one short line per request, no noise
        print(f"{self.command} {self.path} {args[1] if len(args) > 1 else ''}", flush=True)


def serve_site(board: Path, port: int = 8000, announce=print) -> None:
    """Build the site of ``board`` into a temporary folder and serve it until Ctrl-C (``KeyboardInterrupt``)."""
    check_board(board)
    with tempfile.TemporaryDirectory(prefix="dogma-bench-site-") as folder:
        site = build_site(Path(board), Path(folder))
        try:
            server = http.server.ThreadingHTTPServer(("127.0.0.1", port),
                                                     functools.partial(_Handler, directory=str(site)))
        except OSError as err:
            raise DogmaBenchError(f"cannot serve on 127.0.0.1:{port} (port in use? {err.strerror}); "
                                  "pick another with --port") from None
        with server:
            announce(f"serving the leaderboard at http://127.0.0.1:{server.server_address[1]}/ (Ctrl-C stops)")
            try:
                server.serve_forever()
            except KeyboardInterrupt:
                announce("stopped")
