"""Print the LIGGGHTS deck a scene file renders to, without running it."""
from __future__ import annotations

import sys

from ..deck import render_deck
from ..scene import load_scene


def configure(p) -> None:
    p.add_argument("scene", help="scene file (TOML)")


def main(args) -> int:
    scene = load_scene(args.scene)
    sys.stdout.write(render_deck(scene))
    return 0
