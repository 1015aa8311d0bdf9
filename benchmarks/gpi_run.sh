#!/usr/bin/env bash
# GPI transfer on Axes-hard (bounded arena, the AxesEnv default): multi-task (4 policies) vs
# single-policy models, second-order and linear; transfer to the 4 test goals with GPI, without
# GPI (test goal 4+k acts with policy k), and today's single-policy transfer. One run at a time.
# Kinds (each trains once and is reused by its transfers):
#   multistop  multi-task SFs, loss.terminal=stop, gamma 0.99 (the defaults)   -> gpistop, nogpistop
#   multiabs   multi-task SFs, loss.terminal=absorbing, gamma $GPI_GAMMA (0.5) -> gpiabs, nogpiabs
#   multi      multi-task SFs, loss.terminal=absorbing, gamma 0.99             -> gpi, nogpi
#   single     today's single-policy model and transfer                        -> single
#   singleshort  the same with gamma $GPI_GAMMA (the horizon alone, a control)   -> singleshort
#   [MODELS="second_order linear"] [KINDS="multistop multiabs single"] [GPI_GAMMA=0.5] \
#   bash benchmarks/gpi_run.sh SEED OUT_DIR [TRAIN_FRAMES] [TRANSFER_FRAMES]
set -euo pipefail
SEED=${1:-0}; OUT=${2:-runs/gpi}; TRAIN=${3:-120000}; TRANSFER=${4:-50000}
export OMP_NUM_THREADS=1
common="logger.backend=none progress=false seed=$SEED"
train_anneal=$((TRAIN * 2 / 3)); transfer_anneal=$((TRANSFER * 4 / 5))
for model in ${MODELS:-second_order linear}; do
  for kind in ${KINDS:-multistop multiabs single}; do
    # multi-task SFs read the agent's position alone (task-independent state, the goal
    # comes from task_id)
    multi="model.num_policies=4 model.observation_key=position"
    case $kind in
      multistop) extra="$multi loss.terminal=stop"; modes="gpistop nogpistop";;
      multiabs) extra="$multi loss.terminal=absorbing loss.gamma=${GPI_GAMMA:-0.5}"; modes="gpiabs nogpiabs";;
      multi) extra="$multi loss.terminal=absorbing"; modes="gpi nogpi";;
      single) extra=""; modes="single";;
      singleshort) extra="loss.gamma=${GPI_GAMMA:-0.5}"; modes="singleshort";;
      *) echo "unknown kind $kind (multistop | multiabs | multi | single | singleshort)" >&2; exit 2;;
    esac
    dir=$OUT/seed$SEED/train_${model}_${kind}
    [ -f "$dir/summary.json" ] || timeout 1500 python examples/train.py model=$model $extra $common \
      collector.total_frames=$TRAIN exploration.annealing_frames=$train_anneal output_dir=$dir
    for mode in $modes; do
      tdir=$OUT/seed$SEED/transfer_${model}_${mode}
      textra=""; case $mode in nogpi*) textra="transfer.gpi=false";; esac
      [ -f "$tdir/summary.json" ] || timeout 900 python examples/transfer.py $common $textra \
        transfer.checkpoint=$dir/checkpoint.pt collector.total_frames=$TRANSFER \
        exploration.annealing_frames=$transfer_anneal output_dir=$tdir
    done
  done
done
