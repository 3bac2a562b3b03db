"""`fruitapp app` and `config`: the dashboard served with Voila, a config preset as JSON."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..app.browse import DEVICE_ENV
from ..app.server import serve
from ..core.atomic import atomic_write_text
from ..core.config import PRESETS
from ..core.errors import FruitappError
from .options import add_device_option, base_config

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_PORT = 8866

def cmd_config(args: argparse.Namespace) -> int:
    text = base_config(args).to_json()
    if args.out:
        atomic_write_text(Path(args.out), text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0


def find_notebook() -> Path:
    for candidate in (Path.cwd() / "app.ipynb", REPO_ROOT / "app.ipynb"):
        if candidate.is_file():
            return candidate
    raise FruitappError("app.ipynb not found in the current folder or the fruitapp checkout")


def cmd_app(args: argparse.Namespace) -> int:
    notebook = find_notebook()
    env = dict(os.environ)
    if args.data_root:
        env["FRUITAPP_DATA_ROOTS"] = os.pathsep.join(str(Path(p).resolve()) for p in args.data_root)
    if args.scheduler:
        env["FRUITAPP_SCHEDULER"] = args.scheduler
    if args.device:
        env[DEVICE_ENV] = args.device
    return serve(notebook, args.host, args.port, args.token, env, extra_hosts=tuple(args.allow_host or ()))


def add_parsers(sub, common) -> None:
    p = sub.add_parser("config", parents=[common], help="print a config preset as JSON, to edit and pass to --config")
    p.add_argument("--preset", choices=sorted(PRESETS), default="default")
    p.add_argument("--out", type=Path, metavar="JSON", help="write to this file instead of printing")
    p.set_defaults(func=cmd_config, config=None)

    p = sub.add_parser("app", parents=[common], help="serve the dashboard (Voila) on this machine",
                       description="Serve app.ipynb with Voila. Binds to 127.0.0.1 unless --host says otherwise.")
    p.add_argument("--port", type=int, default=DEFAULT_PORT)
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--token", default=None, help="the secret the page's URL must carry (default: a new random one "
                   "per launch, printed with the URL)")
    p.add_argument("--allow-host", action="append", metavar="NAME",
                   help="a host name the page may be opened under besides 127.0.0.1/localhost (repeatable; "
                        "e.g. this machine's name with --host 0.0.0.0)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                   help="the Dask scheduler the page's parallel runs go to (only here: the page cannot set one)")
    add_device_option(p)
    p.add_argument("--data-root", action="append", type=Path, metavar="DIR",
                   help="folder the dashboard may open datasets from (repeatable; default data_samples/)")
    p.set_defaults(func=cmd_app)
