"""Training throughput (samples/s) of the action expert per model preset and batch size.

    python benchmarks/train_throughput.py                       # GPU defaults
    python benchmarks/train_throughput.py --presets tiny,small --batch-sizes 32,128 \
        --out benchmarks/results/train_throughput_cpu.json       # what a CPU run can afford

Writes a JSON file with the provenance (`a3_jax.provenance`: device, versions, date) and one row
per (preset, batch size).
"""

import argparse
import json
import pathlib

from a3_jax.models import preset
from a3_jax.provenance import provenance
from a3_jax.train import throughput


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", default="small,large")
    parser.add_argument("--batch-sizes", default="64,256,1024")
    parser.add_argument("--steps-per-call", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default="benchmarks/results/train_throughput.json")
    args = parser.parse_args()
    rows = []
    for name in args.presets.split(","):
        for batch in (int(b) for b in args.batch_sizes.split(",")):
            row = {"preset": name, **throughput.measure(
                preset(name), batch, steps_per_call=args.steps_per_call, repeats=args.repeats)}
            print(json.dumps(row), flush=True)
            rows.append(row)
    result = {"meta": provenance(benchmark="train_throughput"), "rows": rows}
    path = pathlib.Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
