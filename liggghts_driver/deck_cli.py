"""Print the LIGGGHTS deck a scene file renders to, without running it."""
from __future__ import annotations

import sys

from .deck import render_deck
from .errors import SceneError
from .scene import load_scene


def configure(p) -> None:
    p.add_argument("scene", help="scene file (TOML)")


def main(args) -> int:
    try:
        scene = load_scene(args.scene)
    except SceneError as e:
        print(f"embankment: {e}", file=sys.stderr)
        return 2
    sys.stdout.write(render_deck(scene))
    return 0
