"""A fleet's dispatcher in a process of its own: ``python -m agent.dispatch --vehicles N``.

It holds the order book (``OUT/orders.sqlite``, SQLite in WAL mode, ``agent.orders``), serves the orders API and
the page (``agent.api``: the same routes as ``agent.serve``'s) and gives each order to one of its N vehicles, whose
companions run beside their autopilots in processes of their own and report to it (``agent.companions``)::

    python -m agent.dispatch --vehicles 2 --http 127.0.0.1:8080
    python -m agent.serve --dispatcher http://127.0.0.1:8080 --vehicle 0 \\
        --connect udpin://0.0.0.0:14540 --camera udp://0.0.0.0:5600
    python -m agent.serve --dispatcher http://127.0.0.1:8080 --vehicle 1 \\
        --connect udpin://0.0.0.0:14541 --camera udp://0.0.0.0:5601

With ``--token-file``, every request carries the token, the companions' reports too (their ``--token-file``). A
dispatcher killed with SIGKILL and started again on the same ``--out`` loses nothing and flies nothing twice: the
companions fly on meanwhile and tell it what became of their orders when it answers again. SIGTERM or Ctrl-C stop it
at once (its book is on disk as each order last moved); the companions finish their flights and wait for it.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from agent.flight.config import REPO
from agent.tokens import read_token
from sim.config import ConfigError


def main(argv: list[str] | None = None) -> int:
    from agent.api import serve_api
    from agent.companions import RemoteFleet
    from agent.orders import OrderBook
    from agent.serve import parse_http, service_mission, stop_on_sigterm
    from sim.world_loader import load_mission_world

    args = _parser().parse_args(argv)
    try:
        host, port = parse_http(args.http, args.token_file)
        if not 1 <= args.vehicles <= 16:
            raise ValueError(f"--vehicles {args.vehicles}: expected 1 to 16")
        token = read_token(args.token_file) if args.token_file else None
        base = service_mission(args.mission, args.world, args.home)
    except (ValueError, ConfigError) as e:
        print(f"agent.dispatch: {e}", file=sys.stderr)
        return 2
    out = Path(args.out or REPO / "runs" / "dispatch")
    book = OrderBook(out / "orders.sqlite")
    fleet = RemoteFleet(book, base, load_mission_world(base), args.vehicles, log=lambda text: print(text, flush=True))
    signal.signal(signal.SIGTERM, stop_on_sigterm)
    fleet.keep_writing_off()
    print(f"dispatcher of {args.vehicles} vehicles in {base.name} ({base.world}); their companions report to "
          f"POST /companions/I", flush=True)
    try:
        return serve_api(fleet, fleet.services, host, port, out, token, deliveries=False)
    except KeyboardInterrupt:
        print("agent.dispatch: stopping", flush=True)
        return 0
    finally:
        book.close()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m agent.dispatch", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vehicles", type=int, default=1, help="how many vehicles (companions 0 to N-1; default 1)")
    p.add_argument("--mission", default="missions/D1.yaml",
                   help="the fleet's world, home, fence and cruise altitude (default %(default)s)")
    p.add_argument("--world", default=None, help="as agent.serve's --world")
    p.add_argument("--home", default=None, metavar="LAT,LON[,ALT_M]", help="as agent.serve's --home")
    p.add_argument("--http", default="127.0.0.1:8080", help="where the orders API, the page and the companions' "
                                                             "link listen (port 0: any free port)")
    p.add_argument("--token-file", default=None, metavar="PATH",
                   help="a file whose first line is the token every request must carry, the companions' too")
    p.add_argument("--out", default=None, help="folder for orders.sqlite (default runs/dispatch)")
    return p


if __name__ == "__main__":
    sys.exit(main())
