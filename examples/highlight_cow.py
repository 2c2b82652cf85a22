"""Highlight a region on pymeshlab's cow with CLIP (needs CLIP weights).

    python examples/highlight_cow.py --region hat            # ViT-B-32:openai on CPU, downloads on first use
    python examples/highlight_cow.py --clip ViT-B-32:/path/to/open_clip_pytorch_model.bin

Same as ``hl highlight --example cow --object cow --region hat``.
"""

import argparse
from pathlib import Path

import pymeshlab

import hl


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--region", default="hat")
    parser.add_argument("--clip", default="auto")
    parser.add_argument("--iterations", type=int, default=2500)
    parser.add_argument("-o", "--output", default="runs/cow-hat")
    args = parser.parse_args()

    mesh = hl.load_mesh(Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "cow.obj")
    config = hl.preset("paper", object="cow", region=args.region, clip=args.clip)
    config.optim.iterations = args.iterations
    result = hl.highlight(mesh, config=config, run_dir=args.output)
    print(f"{result.mask.mean():.1%} of the cow's vertices are '{args.region}'; see {args.output}/renders/final.png")


if __name__ == "__main__":
    try:
        main()
    except hl.InputError as error:
        raise SystemExit(f"error: {error}")
