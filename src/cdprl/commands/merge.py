"""``cdprl merge --out OUT.h5 IN1.h5 IN2.h5 ...``: concatenate dataset shards into one dataset."""

from __future__ import annotations

import argparse

from cdprl.commands.common import check_outputs
from cdprl.dataset import merge_datasets, read_dataset


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="merged dataset (HDF5), written atomically")
    p.add_argument("inputs", nargs="+", help="dataset shards (HDF5), merged in the given order")


def main(args: argparse.Namespace) -> int:
    check_outputs(files=[args.out])
    digest = merge_datasets(args.inputs, args.out)
    ds = read_dataset(args.out)
    print(f"{args.out}: {ds.n} transitions, {ds.n_episodes} episodes, content_hash {digest}")
    return 0
