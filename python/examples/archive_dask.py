"""Every scan of an archive to LAS, in parallel with Dask: the local scheduler on one machine,
the same code on a cluster (pass its address as DASK_SCHEDULER).

    python archive_dask.py ARCHIVE_DIR [RIG.toml]
"""

import os
import sys
from pathlib import Path

import dask.bag

import pantilt


def convert_one(scan: Path, rig: pantilt.Rig) -> tuple[str, int]:
    counts = pantilt.convert(scan, scan.with_suffix(".las"), rig=rig, on_bad_line="skip")
    return scan.name, counts.written


def main() -> None:
    archive = Path(sys.argv[1])
    rig = pantilt.Rig.load(sys.argv[2]) if len(sys.argv) > 2 else pantilt.Rig()
    scans = sorted(p for p in archive.iterdir() if p.suffix in {".csv", ".txt", ".bin", ".log"})
    # dask.bag is not annotated: the one call mypy cannot check.
    bag = dask.bag.from_sequence(  # type: ignore[no-untyped-call]
        scans, npartitions=max(1, len(scans) // 4)
    ).map(convert_one, rig=rig)
    # pantilt releases the GIL: threads convert in parallel without pickling anything.
    address = os.environ.get("DASK_SCHEDULER")
    if address:
        from dask.distributed import Client

        with Client(address):
            done = bag.compute()
    else:
        done = bag.compute(scheduler="threads")
    for name, written in done:
        print(f"{name}: {written} points")


if __name__ == "__main__":
    main()
