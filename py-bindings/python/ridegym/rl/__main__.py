"""The ``ridegym-rl`` command (also ``python -m ridegym.rl``): ``train``, ``evaluate``,
``compare``, ``oracle``, ``damping``."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(
        prog="ridegym-rl", description="Learned speed policies for ridegym."
    )
    sub = p.add_subparsers(dest="command", required=True)
    from . import evaluate, train

    train.add_arguments(sub.add_parser("train", help="train PPO, SAC or TD3"))
    evaluate.add_arguments(
        sub.add_parser("evaluate", help="evaluate a trained run or the pretrained policy")
    )
    ex = sub.add_parser(
        "export", help="export a trained run as a shipped pretrained policy (JSON MLP)"
    )
    ex.add_argument("run", help="run directory or model zip")
    ex.add_argument("--name", default="ppo", help="policy name (default ppo)")
    ex.add_argument("--out-dir", default=None, help="directory (default: the package's weights/)")
    extra = {}
    for name in ("compare", "oracle", "damping"):
        try:
            module = __import__(f"ridegym.rl.{name}", fromlist=["add_arguments"])
        except ImportError:
            continue  # not installed in this build
        module.add_arguments(
            sub.add_parser(name, help=(module.__doc__ or name).strip().splitlines()[0])
        )
        extra[name] = module
    args = p.parse_args(argv)
    if args.command == "train":
        return train.run(args, argv[1:])
    if args.command == "export":
        from .pretrained import WEIGHTS_DIR, export_pretrained

        path = export_pretrained(args.run, args.name, args.out_dir or WEIGHTS_DIR)
        print(f"wrote {path} and its .meta.json")
        return 0
    if args.command == "evaluate":
        return evaluate.run(args)
    return int(extra[args.command].run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
