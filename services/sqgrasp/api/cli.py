"""``sqgrasp serve [--service ...] [--store] [--host] [--http-port] [--grpc-port] [--redis-url]``."""

from __future__ import annotations

import argparse

from . import SERVICES


def cmd_serve(args: argparse.Namespace) -> int:
    from ..logging_setup import setup_logging
    from ..settings import load_settings
    from .serve import serve

    settings = load_settings(
        store=args.store,
        host=args.host,
        http_port=args.http_port,
        grpc_port=args.grpc_port,
        redis_url=args.redis_url,
    )
    setup_logging(settings.log_level)
    services = SERVICES if args.service == "all" else (args.service,)
    return serve(settings, services, grace=args.grace, preload=args.preload or ())


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``serve`` sub-command (flags override the SQ_* environment)."""
    p = subparsers.add_parser(
        "serve",
        help="run the services (gRPC + REST); all three in one process by default",
        description="Run the decomposition, grasp and model services: gRPC (with health and "
        "reflection) and REST (OpenAPI at /docs) in one process.",
    )
    p.add_argument(
        "--service",
        choices=("all", *SERVICES),
        default="all",
        help="run one service alone (default: all three)",
    )
    p.add_argument(
        "--store", default=None, help="artifact store dir or redis:// URL (env SQ_STORE)"
    )
    p.add_argument("--host", default=None, help="bind address (env SQ_HOST; default 127.0.0.1)")
    p.add_argument(
        "--http-port", type=int, default=None, help="REST port (env SQ_HTTP_PORT; default 8080)"
    )
    p.add_argument(
        "--grpc-port", type=int, default=None, help="gRPC port (env SQ_GRPC_PORT; default 50051)"
    )
    p.add_argument(
        "--redis-url",
        default=None,
        help="Redis for jobs (env SQ_REDIS_URL; default: jobs run in this process)",
    )
    p.add_argument(
        "--grace", type=float, default=5.0, help="seconds in-flight calls get on shutdown"
    )
    p.add_argument(
        "--preload",
        nargs="+",
        default=None,
        metavar="OBJECT_ID",
        help="mesh ids whose grasp query indexes are loaded before health reports SERVING",
    )
    p.set_defaults(func=cmd_serve)
