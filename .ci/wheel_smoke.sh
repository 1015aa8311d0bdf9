#!/usr/bin/env bash
# Packaging check: build the sdist and the wheel, install the wheel into a clean venv,
# import it from outside the repository and train for a few seconds, then plot the run
# with the installed `sosf-plot` command. Usage: bash .ci/wheel_smoke.sh [python]
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY=${1:-python}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT

SECONDS=0
"$PY" -m build --outdir "$WORK/dist" . >"$WORK/build.log" 2>&1 || { cat "$WORK/build.log"; exit 1; }
ls "$WORK"/dist/torchrl_sosf-*.tar.gz "$WORK"/dist/torchrl_sosf-*.whl
tar -tzf "$WORK"/dist/torchrl_sosf-*.tar.gz >"$WORK/sdist.txt"
grep -q "torchrl_sosf/envs/axes.py" "$WORK/sdist.txt"
echo "build: ${SECONDS}s"

python3 -m venv "$WORK/venv"
"$WORK/venv/bin/pip" install -q -c "$ROOT/constraints.txt" "$WORK"/dist/torchrl_sosf-*.whl
echo "build + clean install: ${SECONDS}s"

cd "$WORK"  # away from the checkout: the installed package must be the one imported
OMP_NUM_THREADS=1 timeout 300 "$WORK/venv/bin/python" - <<'PY'
import pathlib, sys, time
import torchrl_sosf
from torchrl_sosf.experiments import TrainConfig, run

assert "site-packages" in torchrl_sosf.__file__, torchrl_sosf.__file__
print("torchrl_sosf", torchrl_sosf.__version__, "from", pathlib.Path(torchrl_sosf.__file__).parent)
cfg = TrainConfig()
# about a minute on 2 CPU cores: a third of the README's run, epsilon annealed faster
cfg.collector.total_frames = 100_352
cfg.exploration.annealing_frames = 60_000
cfg.eval.interval_frames = 50_176
cfg.output_dir, cfg.progress = "smoke_run", False
start = time.perf_counter()
result = run(cfg)
print(f"smoke training: {result.frames} frames in {time.perf_counter() - start:.1f} s, "
      f"score {result.score:.3f}, eval {result.eval_score:.3f}")
assert result.frames == 100_352 and result.checkpoint.is_file() and result.metrics.is_file()
PY
"$WORK/venv/bin/sosf-plot" smoke_run
test -s smoke_run/plots/learning_curve.png
echo "wheel smoke test: OK"
