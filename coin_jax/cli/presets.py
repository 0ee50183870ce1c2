"""`coin-jax presets`: the built-in arms, one line each: name, kind, joints, description."""

from __future__ import annotations


def add_parser(subparsers) -> None:
    subparsers.add_parser("presets", help="list the built-in arms").set_defaults(func=run)


def run(args) -> None:
    from ..planar import preset, preset_description, preset_names
    from ..spatial import spatial_preset_descriptions, spatial_presets
    for name in preset_names():
        print(f"{name} planar {preset(name).n} {preset_description(name)}")
    chains = spatial_presets()
    for name, text in spatial_preset_descriptions().items():
        print(f"{name} spatial {chains[name].n} {text}")
