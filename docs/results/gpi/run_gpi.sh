#!/usr/bin/env bash
# GPI transfer on Axes-hard: multi-task (4 policies) vs single-policy models, second-order and
# linear; transfer to the 4 test goals with GPI, without GPI (test goal 4+k acts with policy k),
# and today's single-policy transfer. Multi-task SFs with loss.terminal=absorbing and =stop
# (the default). One run at a time.
#   [MODELS="second_order linear"] [KINDS="multi multistop single"] \
#   bash docs/results/gpi/run_gpi.sh SEED OUT_DIR [TRAIN_FRAMES] [TRANSFER_FRAMES]
set -euo pipefail
SEED=${1:-0}; OUT=${2:-runs/gpi}; TRAIN=${3:-120000}; TRANSFER=${4:-50000}
export OMP_NUM_THREADS=1
common="logger.backend=none progress=false seed=$SEED"
train_anneal=$((TRAIN * 2 / 3)); transfer_anneal=$((TRANSFER * 4 / 5))
for model in ${MODELS:-second_order linear}; do
  for kind in ${KINDS:-multi multistop single}; do
    # multi-task SFs read the agent's position alone (task-independent state, the goal
    # comes from task_id); loss.terminal: absorbing (SFs of the shared, non-terminating dynamics) or stop (the default)
    extra=""
    [ "$kind" = multi ] && extra="model.num_policies=4 model.observation_key=position loss.terminal=absorbing"
    [ "$kind" = multistop ] && extra="model.num_policies=4 model.observation_key=position loss.terminal=stop"
    dir=$OUT/seed$SEED/train_${model}_${kind}
    [ -f "$dir/summary.json" ] || timeout 1500 python examples/train.py model=$model $extra $common \
      collector.total_frames=$TRAIN exploration.annealing_frames=$train_anneal output_dir=$dir
    case $kind in multi) modes="gpi nogpi";; multistop) modes="gpistop nogpistop";; *) modes="single";; esac
    for mode in $modes; do
      tdir=$OUT/seed$SEED/transfer_${model}_${mode}
      textra=""; case $mode in nogpi*) textra="transfer.gpi=false";; esac
      [ -f "$tdir/summary.json" ] || timeout 900 python examples/transfer.py $common $textra \
        transfer.checkpoint=$dir/checkpoint.pt collector.total_frames=$TRANSFER \
        exploration.annealing_frames=$transfer_anneal output_dir=$tdir
    done
  done
done
