"""`python -m bss.predict MODEL_DIR INPUT... --out DIR`: the command line of bss.predict (its docstring says what
it writes); a user-caused error is one line `predict: <message>` and exit status 1, as in every stage."""
from __future__ import annotations

import argparse
from pathlib import Path

import bss.predict as predict_module
from bss import cli
from bss.config import ConfigError
from bss.predict.outputs import DEPTH_FORMATS


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m bss.predict", description=predict_module.__doc__.splitlines()[0],
                                     epilog="Reference: docs/predict.md")
    parser.add_argument("model_dir", type=Path, metavar="MODEL_DIR",
                        help="a supervise_, bootstrap_ or selfsup_ output folder, or an imported checkpoint's")
    parser.add_argument("inputs", nargs="+", type=Path, metavar="INPUT",
                        help="image files (png, jpg), folders of frames (name order), video files (mp4, avi, mkv, mov)")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--batch", type=int, default=predict_module.DEFAULT_BATCH, help="frames per network call")
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto",
                        help="auto: CUDA when present, else the CPU")
    parser.add_argument("--height", type=int, help="network input height (default: the size it trained at)")
    parser.add_argument("--width", type=int, help="network input width (with --height; multiples of 32)")
    parser.add_argument("--depth-format", choices=DEPTH_FORMATS, default="png",
                        help="depth values as 16-bit PNG in mm (png) or float32 metres (npy)")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    if (args.height is None) != (args.width is None):
        raise ConfigError("--height and --width: give both or neither")
    size = None if args.height is None else (args.height, args.width)
    summary = predict_module.predict(args.model_dir, args.inputs, args.out, batch=args.batch, device=args.device,
                                     size=size, depth_format=args.depth_format)
    print(summary.line())


def run(argv: list[str] | None = None) -> int:
    """main(argv); a user-caused error (bss.cli.USER_ERRORS) printed as one line, exit status 1."""
    return 0 if cli.call(lambda: main(argv), "predict")[0] else 1


if __name__ == "__main__":
    raise SystemExit(run())
