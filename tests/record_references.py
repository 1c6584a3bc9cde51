"""Record, on this kind of machine, what the code before the speed rewrite gave (625a81c): the
sensor replay, the control replay and the plant recorder, each with the recorder as it was
when its first recording was made, into ``tests/data/NAME.<fingerprint>.SUFFIX``
(``tests/references.py`` says why the recordings depend on the machine).

    python tests/record_references.py            # a checkout of 625a81c at /tmp/wt_head is made if missing

It then checks the current code against the new recordings as the tests do.
"""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
OLD = "625a81c"
# recording -> (the commit whose recorder script made the first recording, its path)
RECORDERS = {"sensor_replay.npz": ("fc949f2", "tests/sensor_replay.py"),
             "control_replay.npz": ("bb40600", "tests/control_replay.py")}
PLANT = "plant_record_625a81c.json"
PLANT_STEPS = 1500


def _git(*args: str, cwd: Path = ROOT) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout


def main() -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from references import array_stats, numerics_fingerprint
    fp = numerics_fingerprint()
    tree = Path("/tmp/wt_head")
    if not (tree / "vehicle").is_dir():
        _git("worktree", "add", "--force", "--detach", str(tree), OLD)
    print(f"numerics fingerprint {fp}; the code before: {tree} at {_git('rev-parse', '--short', 'HEAD', cwd=tree).strip()}")
    for name, (commit, script) in RECORDERS.items():
        rec = tree / "tests" / f"_record_{Path(script).name}"
        rec.write_text(_git("show", f"{commit}:{script}"))
        out = DATA / f"{Path(name).stem}.{fp}{Path(name).suffix}"
        subprocess.run([sys.executable, str(rec), str(out)], cwd=tree, check=True, timeout=1800,
                       env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"})
        print("wrote", out.relative_to(ROOT))
    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / "plant.npz"
        subprocess.run([sys.executable, str(ROOT / "tests" / "plant_record.py"), str(tree), str(npz),
                        str(PLANT_STEPS)], cwd=tree, check=True, timeout=1800)
        with np.load(npz) as d:
            arrays = {k: d[k] for k in d.files}
    first = json.loads((DATA / PLANT).read_text())
    ref = {"commit": first["commit"], "n_steps": PLANT_STEPS, "recorder": first["recorder"],
           "fingerprint": fp,
           "sha256": {k: hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()
                      for k, a in arrays.items()},
           "stats": {k: array_stats(a) for k, a in arrays.items()}}
    out = DATA / f"{Path(PLANT).stem}.{fp}.json"
    out.write_text(json.dumps(ref, indent=1, sort_keys=True) + "\n")
    print("wrote", out.relative_to(ROOT))
    subprocess.run([sys.executable, "-m", "pytest", "-q", "tests/test_core_speed.py",
                    "tests/test_control_speed.py", "tests/test_plant_speed.py"], cwd=ROOT, check=True)


if __name__ == "__main__":
    main()
