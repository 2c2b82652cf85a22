"""Highlighter options shared by ``hl highlight``, ``hl-edit`` and ``hl-segment``."""

from __future__ import annotations

import argparse
import math

from .config import PRECISIONS, PRESETS, HighlightConfig, preset
from .errors import InputError
from .normalize import UP_AXES


def add_highlight_options(parser: argparse.ArgumentParser, group_title: str = "highlighter options") -> None:
    """Add the options that configure an optimisation (all default to the preset's values)."""
    g = parser.add_argument_group(group_title)
    g.add_argument("--preset", default="paper", choices=sorted(PRESETS),
                   help="base configuration (default: paper = the paper's settings)")
    g.add_argument("--clip", default=None, metavar="SPEC",
                   help="CLIP model: ARCH:PRETRAINED (e.g. ViT-B-32:openai), ARCH:/path/to/checkpoint, "
                        "ARCH:random (testing only) or auto (default: ViT-L-14:openai on CUDA, ViT-B-32:openai "
                        "on CPU; $HL_CLIP_CHECKPOINT overrides auto)")
    g.add_argument("--iterations", type=int, default=None, metavar="N", help="optimisation steps (paper: 2500)")
    g.add_argument("--views", type=int, default=None, metavar="N", help="views per iteration (paper: 5)")
    g.add_argument("--lr", type=float, default=None, help="Adam learning rate (paper: 1e-4)")
    g.add_argument("--seed", type=int, default=None, help="random seed (default 0); same seed, same result on CPU")
    g.add_argument("--device", default=None, help="auto, cpu, cuda or cuda:N (default auto)")
    g.add_argument("--precision", default=None, choices=PRECISIONS,
                   help="arithmetic of CLIP's image encoder (default auto: bf16 on CPUs where a start-up probe "
                        "finds it clearly faster, bf16 on CUDA GPUs that have it natively, else fp16 on CUDA, "
                        "else fp32); the field, loss and optimiser stay fp32")
    g.add_argument("--threads", type=int, default=None, metavar="N",
                   help="torch CPU threads (default: torch's choice; recorded in config.json, since CPU results "
                        "are bit-identical only at the same thread count)")
    g.add_argument("--up", default=None, choices=UP_AXES, help="axis of the mesh that points up (default y)")
    g.add_argument("--primary-view", default=None, metavar="AZIM,ELEV",
                   help="primary view in degrees (default: the best of a 360-degree ring, scored by CLIP)")
    g.add_argument("--field-budget", default=None, metavar="N|exact",
                   help="field evaluations per iteration (default 2048; 'exact' = every vertex every iteration)")
    g.add_argument("--bank-size", type=int, default=None, metavar="N",
                   help="views rasterised once and drawn from (default 256; 0 = fresh views every iteration)")
    g.add_argument("--checkpoint-every", type=int, default=None, metavar="N",
                   help="write a resumable checkpoint every N iterations (default 100)")
    add_progress_options(g)


def add_progress_options(parser) -> None:
    """``--progress bar|lines|none`` and its short form ``--no-progress``."""
    parser.add_argument("--progress", default="bar", choices=("bar", "lines", "none"),
                        help="progress display: a bar (default), machine-readable 'hl-progress {json}' lines "
                             "on stderr for other programs, or none")
    parser.add_argument("--no-progress", action="store_true", help="no progress display (= --progress none)")


def progress_from_args(args: argparse.Namespace) -> str:
    """The progress mode that ``--progress`` / ``--no-progress`` ask for."""
    return "none" if getattr(args, "no_progress", False) else getattr(args, "progress", "bar")


def parse_primary_view(text: str) -> tuple[float, float]:
    """'AZIM,ELEV' in degrees -> (azimuth, elevation) in radians."""
    try:
        azim, elev = (float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"--primary-view '{text}': expected AZIM,ELEV in degrees, e.g. 30,10") from None
    if not (math.isfinite(azim) and math.isfinite(elev)) or abs(elev) > 90:
        raise InputError(f"--primary-view '{text}': elevation must lie in [-90, 90] degrees")
    return math.radians(azim), math.radians(elev)


def parse_field_budget(text: str) -> int | None:
    """``--field-budget``: a number of field evaluations per iteration, or ``exact`` (None: every vertex)."""
    if text == "exact":
        return None
    try:
        return int(text)
    except ValueError:
        raise InputError(f"--field-budget '{text}': expected a number or 'exact'") from None


def config_from_args(args: argparse.Namespace, object: str | None = None, region: str | None = None
                     ) -> HighlightConfig:
    """The :class:`HighlightConfig` that the parsed options describe."""
    config = preset(args.preset)
    if object is not None:
        config.object = object
    if region is not None:
        config.region = region
    if args.clip is not None:
        config.clip = args.clip
    if args.iterations is not None:
        config.optim.iterations = args.iterations
    if args.views is not None:
        config.views.n_views = args.views
    if args.lr is not None:
        config.optim.lr = args.lr
    if args.seed is not None:
        config.optim.seed = args.seed
    if args.device is not None:
        config.device = args.device
    if args.precision is not None:
        config.precision = args.precision
    if args.threads is not None:
        config.threads = args.threads
    if args.up is not None:
        config.up = args.up
    if args.primary_view is not None:
        config.views.primary_view = parse_primary_view(args.primary_view)
    if args.field_budget is not None:
        config.optim.field_budget = parse_field_budget(args.field_budget)
    if args.bank_size is not None:
        config.views.bank_size = args.bank_size
    if args.checkpoint_every is not None:
        config.optim.checkpoint_every = args.checkpoint_every
    return config
