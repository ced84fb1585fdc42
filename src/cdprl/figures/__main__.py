"""``python -m cdprl.figures NAME --data DATA --out PATH_WITHOUT_EXT``: draw one figure (PNG + PDF)."""

from __future__ import annotations

import argparse
import sys

from cdprl.errors import CdprlError
from cdprl.figures import FIGURES, render


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cdprl.figures", description=__doc__.splitlines()[0])
    p.add_argument("name", choices=sorted(FIGURES), help="figure to draw")
    p.add_argument("--data", required=True, help="data file the figure is drawn from (CSV/JSON)")
    p.add_argument("--out", required=True, help="output path without extension (.png and .pdf are written)")
    p.add_argument("--dpi", type=int, default=None, help="PNG resolution (default: cdprl.plotting.DPI)")
    p.add_argument("--prov", default=None, help="also write a provenance sidecar JSON here")
    args = p.parse_args(argv)
    try:
        paths = render(args.name, args.data, args.out, dpi=args.dpi)
        if args.prov:
            from cdprl.provenance import write_sidecar

            write_sidecar(
                args.prov,
                f"figure:{args.name}",
                {"name": args.name, "dpi": args.dpi},
                inputs=[args.data],
                extra={"outputs": [str(q) for q in paths]},
            )
    except (CdprlError, OSError) as exc:
        print(f"cdprl figures {args.name}: error: {exc}", file=sys.stderr)
        return 1
    for q in paths:
        print(f"wrote {q}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
