"""Writes a copy of a wheel without the files a headless run never imports, to fit the GPU carry.

    python benchmarks/slim_wheel.py FULL.whl OUT_DIR [--drop PREFIX ...]

The device machine takes at most 64 MiB of working tree and carried wheels; the mujoco 3.17.0
wheel is 26.7 MB, 9 MB of it the interactive viewer and renderers (`mujoco/experimental/`, the
Filament renderer), which MJX and `import mujoco` never load. The copy keeps every other file
byte for byte and drops the removed files' lines from the wheel's RECORD, so pip installs it.
"""

import argparse
import zipfile
from pathlib import Path

DROP = ("mujoco/experimental/", "mujoco/_render_filament")


def slim(source: Path, out_dir: Path, drop: tuple[str, ...]) -> Path:
    """Writes `out_dir/<source's name>` without the members starting with one of `drop`."""
    target = out_dir / source.name
    if target.resolve() == source.resolve():
        raise SystemExit("write the slim wheel into another directory than the full one")
    with zipfile.ZipFile(source) as full, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED,
                                                          compresslevel=9) as out:
        for item in full.infolist():
            if item.filename.startswith(drop):
                continue
            data = full.read(item)
            if item.filename.endswith(".dist-info/RECORD"):
                lines = data.decode().splitlines()
                data = ("\n".join(l for l in lines if not l.startswith(drop)) + "\n").encode()
            out.writestr(item, data)
    return target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("wheel", type=Path)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--drop", nargs="*", default=list(DROP), help=f"member prefixes to leave out (default {DROP})")
    args = parser.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    target = slim(args.wheel, args.out_dir, tuple(args.drop))
    print(f"{target}: {args.wheel.stat().st_size / 1e6:.1f} MB -> {target.stat().st_size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
