"""Print the LIGGGHTS deck a scene file renders to, without running it."""
from __future__ import annotations

import sys

from .box import wedge_warning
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
    warning = wedge_warning(scene)
    if warning:
        print(f"embankment: {warning}", file=sys.stderr)
    sys.stdout.write(render_deck(scene))
    return 0
