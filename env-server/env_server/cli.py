"""`python -m env_server serve ...`: parse flags, bind, print the readiness line, serve."""

from __future__ import annotations

import os

# Before anything imports mujoco or pygame: headless rendering by default.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import argparse  # noqa: E402
import asyncio  # noqa: E402
import ipaddress  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import socket  # noqa: E402
import sys  # noqa: E402

import uvicorn  # noqa: E402
import uvloop  # noqa: E402

from . import busy_poll, http_protocol  # noqa: E402
from .app import App  # noqa: E402
from .config import (  # noqa: E402
    ALLOW_HOSTS_VAR,
    WILDCARD_ADDRESSES,
    ServerConfig,
    host_entry,
    hosts_from_env,
    insecure_from_env,
    load_plugins,
    read_allowlist_file,
)

DESCRIPTION = """\
Serve Gymnasium, dm_control and the project's environments over HTTP/JSON
(protocol/PROTOCOL.md).

Environment variables:
  ENV_SERVER_TOKEN    bearer token: the way to give one (a --token on the command
                      line is visible to every user of the machine in `ps`)
  ENV_SERVER_TOKEN_FILE
                      a file whose first line is the token, where ENV_SERVER_TOKEN
                      is unset (a Docker or Kubernetes secret: /run/secrets/NAME)
  ENV_SERVER_INSECURE_NO_TOKEN
                      1 / true / yes: as --insecure-no-token
  ENV_SERVER_ALLOW_HOSTS
                      comma-separated Host names to answer besides the loopback
                      ones, as --allow-host
  ENV_SERVER_PLUGINS  comma-separated Python modules imported at startup (and in
                      vector worker processes), e.g. to register extra gymnasium
                      ids; those ids still have to be allowed with --allow
  MUJOCO_GL           MuJoCo's rendering backend (default here: egl)
  SDL_VIDEODRIVER     pygame's video driver for Box2D/classic-control frames
                      (default here: dummy)
"""


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _seconds(text: str) -> float:
    value = float(text)
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds >= 0, got {text}")
    return value


def _host_entry(text: str) -> str:
    try:
        return host_entry(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"not HOST or HOST:PORT: {e}") from None


def _busy_poll_us(text: str) -> float:
    value = float(text)
    if not 0 <= value <= 100_000:  # NaN fails too
        raise argparse.ArgumentTypeError(f"must be a number of µs in [0, 100000], got {text}")
    return value


def parser() -> argparse.ArgumentParser:
    d = ServerConfig(token=None, allowlist=[])  # the defaults, shown in --help
    root = argparse.ArgumentParser(
        prog="python -m env_server",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = root.add_subparsers(dest="command", required=True)
    serve = commands.add_parser(
        "serve",
        help="run the HTTP server",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    serve.add_argument(
        "--host",
        default=d.host,
        help="address to listen on; any but a loopback one needs a token or --insecure-no-token (default: %(default)s)",
    )
    serve.add_argument(
        "--insecure-no-token",
        action="store_true",
        help="serve a non-loopback --host (such as 0.0.0.0) without a token; "
        "without this flag the server refuses to start there unless "
        "ENV_SERVER_TOKEN is set, and with it it warns at start",
    )
    serve.add_argument("--port", type=int, default=d.port, help="TCP port; 0 picks a free one (default: %(default)s)")
    serve.add_argument(
        "--token",
        default=None,
        help="require 'Authorization: Bearer TOKEN' on every route but "
        "/v1/health; prefer $ENV_SERVER_TOKEN, since every user of the "
        "machine sees a command line in `ps` (default: "
        "$ENV_SERVER_TOKEN, else no auth)",
    )
    serve.add_argument(
        "--allow-host",
        action="append",
        type=_host_entry,
        default=[],
        metavar="HOST[:PORT]",
        help="also answer requests whose Host header is HOST (any port) or "
        "HOST:PORT, e.g. the name remote clients use; repeatable. Always "
        "answered: localhost, 127.0.0.1, [::1] and the --host address; "
        "any other Host is refused (421), which keeps out web pages that "
        "rebind their own name to this address",
    )
    serve.add_argument(
        "--allow",
        action="append",
        default=[],
        metavar="ID_OR_PATTERN",
        help="also offer this env id or fnmatch pattern (e.g. 'dm_control/*'); "
        "repeatable; adds to the default allowlist",
    )
    serve.add_argument(
        "--allowlist-file", metavar="FILE", help="also offer the ids/patterns in FILE, one a line, '#' comments"
    )
    serve.add_argument(
        "--max-instances",
        type=_positive,
        default=d.max_instances,
        help="most instances open at once; more is 429 (default: %(default)s)",
    )
    serve.add_argument(
        "--max-body-bytes",
        type=_positive,
        default=d.max_body_bytes,
        help="largest request body; more is 413 (default: %(default)s)",
    )
    serve.add_argument(
        "--max-num-envs",
        type=_positive,
        default=d.max_num_envs,
        help="most copies in one vector instance (default: %(default)s)",
    )
    serve.add_argument(
        "--idle-timeout",
        type=_seconds,
        default=d.idle_timeout_s,
        metavar="SECONDS",
        help="close instances unused this long; 0 never does (default: %(default)s)",
    )
    budget = serve.add_argument_group(
        "budget",
        "server-wide totals over all open instances; a create that would pass one\n"
        "is refused before it is built: over_budget (413) if it could never fit,\n"
        "budget_full (429) while other instances hold the room",
    )
    budget.add_argument(
        "--max-observation-bytes",
        type=_positive,
        default=d.max_observation_bytes,
        metavar="BYTES",
        help="observation bytes held: copies x frame bytes x frame stack, summed over instances (default: %(default)s)",
    )
    budget.add_argument(
        "--max-worker-processes",
        type=_positive,
        default=d.max_worker_processes,
        metavar="N",
        help="worker processes of async vector instances, summed (default: 4 x the CPU count, here %(default)s)",
    )
    budget.add_argument(
        "--max-response-bytes",
        type=_positive,
        default=d.max_response_bytes,
        metavar="BYTES",
        help="largest response; an instance whose steps would answer more is not created (default: %(default)s)",
    )
    budget.add_argument(
        "--q-star-max-work",
        type=_positive,
        default=d.q_star_max_work,
        metavar="CELL_SWEEPS",
        help="most value-iteration work for one Q*, in cells x sweeps; more "
        "is q_star_too_costly (422) (default: %(default)s, a few seconds)",
    )
    clock = serve.add_argument_group("timeouts and concurrency", "timeouts in seconds; a timeout of 0 turns it off")
    clock.add_argument(
        "--call-timeout",
        type=_seconds,
        default=d.call_timeout_s,
        metavar="SECONDS",
        help="most time an env call (build, reset, step, render, Q*, close) "
        "may take; then the instance is broken (env_timeout, 504) and its "
        "worker processes killed (default: %(default)s)",
    )
    clock.add_argument(
        "--env-threads",
        type=_positive,
        default=d.env_threads,
        metavar="N",
        help="most env calls running at once, off the event loop, each on "
        "its instance's own thread; Q* takes at most half (default: "
        "max(8, 4 x the CPU count), here %(default)s)",
    )
    clock.add_argument(
        "--header-timeout",
        type=_seconds,
        default=d.header_timeout_s,
        metavar="SECONDS",
        help="a request head must arrive within this of its first byte (or of "
        "the connection); else request_timeout (408) and the connection "
        "is closed (default: %(default)s)",
    )
    clock.add_argument(
        "--body-timeout",
        type=_seconds,
        default=d.body_timeout_s,
        metavar="SECONDS",
        help="a request body must arrive within this of its head (default: %(default)s)",
    )
    clock.add_argument(
        "--keep-alive-timeout",
        type=_seconds,
        default=d.keep_alive_timeout_s,
        metavar="SECONDS",
        help="close a connection idle between requests this long (default: %(default)s)",
    )
    clock.add_argument(
        "--max-connections",
        type=_positive,
        default=d.max_connections,
        metavar="N",
        help="most open connections; one more is answered too_many_connections "
        "(503) and closed (default: below the open-file limit, here "
        "%(default)s)",
    )
    clock.add_argument(
        "--shutdown-timeout",
        type=_seconds,
        default=d.shutdown_timeout_s,
        metavar="SECONDS",
        help="on SIGTERM/SIGINT, wait this long for requests in flight, then "
        "cancel them and kill worker processes (default: %(default)s)",
    )
    serve.add_argument(
        "--busy-poll",
        type=_busy_poll_us,
        default=busy_poll.DEFAULT_WINDOW_S * 1e6,
        metavar="MICROSECONDS",
        help="after a response, poll the sockets up to this long before the "
        "server sleeps, while clients send their next request that "
        "quickly: spares a halted CPU's wake-up (tens of µs a step on "
        "VMs) for a little CPU; 0 turns it off (default: %(default).0f)",
    )
    serve.add_argument("--debug", action="store_true", help="include tracebacks in env_error responses")
    serve.add_argument(
        "--exit-with-parent", action="store_true", help="exit when the process that started the server dies"
    )
    serve.add_argument(
        "--log-level",
        default="info",
        choices=["critical", "error", "warning", "info", "debug"],
        help="log verbosity on stderr (default: %(default)s)",
    )
    return root


def bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))  # listen() is the caller's, once it has checked the address
    return sock


def _is_loopback(address: str) -> bool:
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


def _check_exposure(address: str, shown: str, token: str | None, insecure: bool) -> None:
    """A token is needed beyond loopback: without one anyone who reaches the port runs envs."""
    if token or _is_loopback(address):
        return
    if not insecure:
        sys.exit(
            f"env-server: refusing to listen on {shown}, which is not a loopback address, "
            "without a token: anyone who can reach it could create and step envs. Set "
            "ENV_SERVER_TOKEN (or ENV_SERVER_TOKEN_FILE), or pass --insecure-no-token "
            "(ENV_SERVER_INSECURE_NO_TOKEN=1) to serve it without one."
        )
    print(
        f"env-server: WARNING: listening on {shown}, not a loopback address, with no token "
        "(--insecure-no-token): anyone who can reach this port can create and step envs.",
        file=sys.stderr,
        flush=True,
    )


async def _exit_with_parent(server, parent: int) -> None:
    while os.getppid() == parent:
        await asyncio.sleep(0.5)
    logging.getLogger("env_server").info("parent process exited; shutting down")
    server.should_exit = True


async def _serve(server, sock: socket.socket, parent: int | None) -> None:
    watcher = asyncio.create_task(_exit_with_parent(server, parent)) if parent else None
    try:
        await server.serve(sockets=[sock])
    finally:
        if watcher is not None:
            watcher.cancel()


def serve(args: argparse.Namespace) -> None:
    # Read before the readiness line: a parent may exit as soon as it has seen it.
    parent = os.getppid() if args.exit_with_parent else None
    logging.basicConfig(
        level=args.log_level.upper(), stream=sys.stderr, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    load_plugins()
    try:
        config = ServerConfig(
            host=args.host,
            port=args.port,
            max_body_bytes=args.max_body_bytes,
            max_instances=args.max_instances,
            max_num_envs=args.max_num_envs,
            idle_timeout_s=args.idle_timeout,
            debug=args.debug,
            max_observation_bytes=args.max_observation_bytes,
            max_worker_processes=args.max_worker_processes,
            max_response_bytes=args.max_response_bytes,
            q_star_max_work=args.q_star_max_work,
            call_timeout_s=args.call_timeout,
            env_threads=args.env_threads,
            header_timeout_s=args.header_timeout,
            body_timeout_s=args.body_timeout,
            keep_alive_timeout_s=args.keep_alive_timeout,
            max_connections=args.max_connections,
            shutdown_timeout_s=args.shutdown_timeout,
        )
        insecure = args.insecure_no_token or insecure_from_env()
    except ValueError as e:
        sys.exit(f"env-server: {e}")
    if args.token:  # else ServerConfig read ENV_SERVER_TOKEN (or its file)
        config.token = args.token
    config.allowlist += args.allow
    try:
        config.allowed_hosts += args.allow_host + hosts_from_env()
    except ValueError as e:
        sys.exit(f"env-server: {ALLOW_HOSTS_VAR}: {e}")
    if config.host not in WILDCARD_ADDRESSES:  # the address clients were told to use
        try:
            config.allowed_hosts.append(host_entry(config.host))
        except ValueError:
            pass  # no address: bind() says why
    if args.allowlist_file:
        config.allowlist += read_allowlist_file(args.allowlist_file)
    sock = bind(config.host, config.port)
    host, port = sock.getsockname()[:2]
    shown = f"[{host}]" if ":" in host else host
    try:
        _check_exposure(host, f"{shown}:{port}", config.token, insecure)
    except SystemExit:
        sock.close()
        raise
    sock.listen(2048)
    app = App(config)
    uv_config = uvicorn.Config(
        app,
        http=http_protocol.configured(busy_poll.protocol_class(args.busy_poll / 1e6, sock.fileno()), config),
        loop="uvloop",
        lifespan="on",
        access_log=False,
        log_level=args.log_level,
        # No WebSocket: browsers open those to any origin without CORS; the protocol has none.
        ws="none",
        # No proxy in front to trust, and no server name to tell: less work per request.
        proxy_headers=False,
        server_header=False,
        timeout_keep_alive=config.keep_alive_timeout_s,
        timeout_graceful_shutdown=config.shutdown_timeout_s or None,
    )
    server = uvicorn.Server(uv_config)
    print(f"env-server listening on http://{shown}:{port}", flush=True)
    try:
        uvloop.run(_serve(server, sock, parent))
    finally:
        stuck = app.manager.pool.running
        if stuck:  # a thread inside a hung env call would hold up the interpreter's exit
            logging.getLogger("env_server").error("exiting with %d env call(s) that never returned", stuck)
            logging.shutdown()
            os._exit(130 if isinstance(sys.exception(), KeyboardInterrupt) else 0)


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    if args.command == "serve":
        try:
            serve(args)
        except KeyboardInterrupt:  # uvicorn re-raises SIGINT after its clean shutdown
            sys.exit(130)
