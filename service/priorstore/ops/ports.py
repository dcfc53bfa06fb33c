"""Is an address free to serve on? `serve` asks before it migrates or prints anything, so a
taken port is one line that names who holds it, not a start-up block and then a traceback."""

import errno
import socket
from pathlib import Path

from .cli_errors import PortUnavailable, UsageError

LISTEN = "0A"  # the state column of /proc/net/tcp for a listening socket


def check_free(host: str, port: int) -> None:
    """Bind and release `host:port` the way uvicorn will bind it (SO_REUSEADDR), or refuse."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except socket.gaierror:
            raise UsageError(f"--host {host}: no such address") from None
        except OSError as exc:
            raise PortUnavailable(_reason(exc, host, port)) from None


def _reason(exc: OSError, host: str, port: int) -> str:
    if exc.errno == errno.EADDRINUSE:
        holder = holder_of(port) or "another program"
        return (
            f"{host}:{port} is already in use by {holder}: stop it, or choose another port "
            "(--port N; make run PORT=N)"
        )
    if exc.errno in (errno.EACCES, errno.EPERM):
        return f"{host}:{port} may not be bound by this user (ports below 1024 need privileges)"
    if exc.errno == errno.EADDRNOTAVAIL:
        return f"{host} is not an address of this machine"
    return f"cannot bind {host}:{port}: {exc.strerror}"


def _listening_inodes(port: int) -> set[str]:
    inodes = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) > 9 and fields[3] == LISTEN and int(fields[1].rsplit(":", 1)[1], 16) == port:
                inodes.add(fields[9])
    return inodes


def holder_of(port: int) -> str | None:
    """`name (pid N)` of a process listening on `port`, when /proc tells (Linux, same user)."""
    inodes = {f"socket:[{inode}]" for inode in _listening_inodes(port)}
    if not inodes:
        return None
    for process in Path("/proc").iterdir():
        if not process.name.isdigit():
            continue
        try:
            if any(str(fd.readlink()) in inodes for fd in (process / "fd").iterdir()):
                return f"{(process / 'comm').read_text().strip()} (pid {process.name})"
        except OSError:  # gone, or another user's
            continue
    return None
