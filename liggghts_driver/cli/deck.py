"""Print the LIGGGHTS deck a scene file renders to, without running it."""
from __future__ import annotations

import sys

from ..deck import render_deck
from ..flows.box import wedge_warning
from ..scene import load_scene


def configure(p) -> None:
    p.add_argument("scene", help="scene file (TOML)")


def main(args) -> int:
    scene = load_scene(args.scene)
    warning = wedge_warning(scene)
    if warning:
        print(f"embankment deck: {warning}", file=sys.stderr)
    sys.stdout.write(render_deck(scene))
    return 0
