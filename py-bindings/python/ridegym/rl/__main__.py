"""The ``ridegym-rl`` command (also ``python -m ridegym.rl``): ``train``, ``evaluate``,
``compare``, ``oracle``."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog="ridegym-rl", description="Learned speed policies for ridegym.")
    sub = p.add_subparsers(dest="command", required=True)
    from . import evaluate, train

    train.add_arguments(sub.add_parser("train", help="train PPO, SAC or TD3"))
    evaluate.add_arguments(sub.add_parser("evaluate", help="evaluate a trained run or the pretrained policy"))
    extra = {}
    for name in ("compare", "oracle"):
        try:
            module = __import__(f"ridegym.rl.{name}", fromlist=["add_arguments"])
        except ImportError:
            continue  # not installed in this build
        module.add_arguments(sub.add_parser(name, help=(module.__doc__ or name).strip().splitlines()[0]))
        extra[name] = module
    args = p.parse_args(argv)
    if args.command == "train":
        return train.run(args, argv[1:])
    if args.command == "evaluate":
        return evaluate.run(args)
    return int(extra[args.command].run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
