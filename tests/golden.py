"""Golden checksums of the tiny synthetic data and their prepared pairs (tests/golden/tiny.json).

    python tests/golden.py          # rewrite tests/golden/tiny.json (after a deliberate change)
    python tests/golden.py --print  # print this machine's checksums as JSON
    python tests/golden.py --variant "CPU description"
                                    # record where this machine's bytes differ (a known variant)

The tiny data are those of the test fixtures (conftest.py: ``size="tiny"``, seed 0), prepared
with the prep tests' presets. ``tests/test_reproducible.py`` compares them with the committed
file, here and under other BLAS / SIMD / libm kernels (docs/REPRODUCIBILITY.md).

Known machine variants (``tests/golden/tiny-variants.json``): a CPU class on which some files
come out differently, with those files' checksums there. A machine passes when its checksums
equal the golden file's, or equal them except for exactly the files of one recorded variant,
with that variant's checksums. The variants are a measured defect of the guarantee, listed in
docs/REPRODUCIBILITY.md, not a tolerance: any other difference fails.
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from pathlib import Path

GOLDEN = Path(__file__).resolve().parent / "golden" / "tiny.json"
VARIANTS = GOLDEN.with_name("tiny-variants.json")
PREPS = {  # prepared folder -> (raw folder, prep preset and overrides of the prep tests)
    "kitti-prepared": ("kitti", "kitti-cpu", ["num_points=2048"]),
    "nuscenes-prepared": ("nuscenes", "nuscenes-cpu",
                          ["num_points=2048", "min_points=2000", "min_in_image=300"]),
}
PREPARED_FILES = ("train.h5", "test.h5", "test_poses.csv")


def tree_sha256(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root``, by relative path."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def generate_raw(base: Path) -> dict[str, Path]:
    from corri2p.synth import generate_kitti, generate_nuscenes

    return {"kitti": generate_kitti(base / "kitti", size="tiny", seed=0),
            "nuscenes": generate_nuscenes(base / "nuscenes", version="v1.0-mini", size="tiny",
                                          seed=0)}


def prepare(name: str, raw: Path, out: Path) -> Path:
    from corri2p.data import kitti, nuscenes

    _, preset, overrides = PREPS[name]
    module = kitti if name.startswith("kitti") else nuscenes
    module.prepare(raw, out, preset=preset, workers=0, overrides=overrides)
    return out


def checksums(raw: dict[str, Path], prepared: dict[str, Path]) -> dict[str, dict[str, str]]:
    """``{folder: {relative path: sha256}}`` of the raw roots and the prepared pair files."""
    out = {name: tree_sha256(root) for name, root in raw.items()}
    for name, folder in prepared.items():
        out[name] = {f: hashlib.sha256((folder / f).read_bytes()).hexdigest()
                     for f in PREPARED_FILES}
    return out


def diff(a: dict, b: dict) -> list[str]:
    """``folder/file`` of every file whose checksum differs between ``a`` and ``b`` (or that
    only one of them has)."""
    return [f"{folder}/{f}" for folder in sorted(set(a) | set(b))
            for f in sorted(set(a.get(folder, {})) | set(b.get(folder, {})))
            if a.get(folder, {}).get(f) != b.get(folder, {}).get(f)]


def flat(sums: dict[str, dict[str, str]]) -> dict[str, str]:
    return {f"{folder}/{f}": h for folder, files in sums.items() for f, h in files.items()}


def load_variants() -> list[dict]:
    return json.loads(VARIANTS.read_text())["variants"] if VARIANTS.exists() else []


def matching_variant(here: dict, golden: dict, variants: list[dict]) -> dict | None:
    """The recorded variant that explains every difference of ``here`` from ``golden`` (the
    same files, with the variant's checksums), or None."""
    changed = diff(here, golden)
    mine = flat(here)
    for variant in variants:
        files = variant["files"]
        if sorted(files) == sorted(changed) and all(mine.get(f) == h for f, h in files.items()):
            return variant
    return None


def compute() -> dict[str, dict[str, str]]:
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        raw = generate_raw(base)
        prepared = {name: prepare(name, raw[src], base / name)
                    for name, (src, _, _) in PREPS.items()}
        return checksums(raw, prepared)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    sums = compute()
    if sys.argv[1:] == ["--print"]:
        print(json.dumps(sums))
    elif sys.argv[1:2] == ["--variant"] and len(sys.argv) == 3:
        golden = json.loads(GOLDEN.read_text())
        changed = diff(sums, golden)
        if not changed:
            sys.exit("this machine's checksums equal the golden file's: no variant to record")
        mine = flat(sums)
        variants = [v for v in load_variants() if sorted(v["files"]) != sorted(changed)]
        variants.append({"machine": sys.argv[2], "files": {f: mine.get(f) for f in changed}})
        VARIANTS.write_text(json.dumps({"variants": variants}, indent=1, sort_keys=True) + "\n")
        print(f"recorded {len(changed)} files of {sys.argv[2]!r} in {VARIANTS}")
    elif sys.argv[1:]:
        sys.exit(__doc__)
    else:
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(sums, indent=1, sort_keys=True) + "\n")
        print(f"wrote {GOLDEN}")
