"""``lerobot-tact fetch-weights``: the ImageNet ResNet18 of the ``paper`` presets into the torch hub cache."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``fetch-weights`` subcommand."""
    return subparsers.add_parser(
        "fetch-weights",
        help="download the ImageNet ResNet18 weights of the paper presets once into the torch hub cache"
        " ($TORCH_HOME/hub/checkpoints, by default ~/.cache/torch/hub/checkpoints) and print where they are",
    )


def run(args) -> int:
    """Print the cached file, or download it there; offline, say how to copy it (exit status 2)."""
    from lerobot_tact.errors import TactError
    from lerobot_tact.training import IMAGENET_BACKBONE, backbone_weights_file, ensure_backbone_weights

    url, path = backbone_weights_file()
    if path.is_file():
        print(f"{IMAGENET_BACKBONE}: already present at {path} ({path.stat().st_size / 1e6:.1f} MB)")
        return 0
    try:
        ensure_backbone_weights()
    except TactError as e:
        raise TactError(
            f"{IMAGENET_BACKBONE} could not be downloaded from {url} ({e.__cause__ or e}). On a host with "
            f"network, run `lerobot-tact fetch-weights` (or download the URL), then copy {path.name} to "
            f"{path}, or point TORCH_HOME at a folder holding hub/checkpoints/{path.name} (a shared one "
            "serves every node of a cluster)"
        ) from None
    print(f"{IMAGENET_BACKBONE}: downloaded from {url} to {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0
