#!/usr/bin/env bash
# Regenerates the logged runs of the emulated F1/10 car that CI replays with
# `resdob hil replay ci/logs/<name>.mcap --check` (tests/hil/test_ci_logs.py).
# Lock-step emulation on a ManualClock: deterministic, so rerunning this script
# reproduces the same logs. Each log is kept under 2 MB.
#
#   usage: bash ci/generate_logs.sh            (from the repository root)
set -euo pipefail
cd "$(dirname "$0")/.."
out=ci/logs
mkdir -p "$out"
# the logs' wall-clock start (log times = start + harness clock): fixed, so reruns are byte for byte
export SOURCE_DATE_EPOCH="${SOURCE_DATE_EPOCH:-1798156800}"

# 1. The paper's arena commute with RES-DOB-CBF, 50 % model error and wind, 20 s.
resdob hil run --interface virtual --emulate --method res-dob-cbf --duration 20 \
  --record "$out/commute_res_dob_cbf.mcap"

# 2. Telemetry dropout (no frames from the car for 0.5 s at t = 6 s): the harness
#    must brake and e-stop within one period of the 100 ms timeout, then recover.
resdob hil run --interface virtual --emulate --method res-dob-cbf --duration 12 \
  --fault-dropout-s 6.0 6.5 --no-latch-estop --recover-periods 50 \
  --record "$out/dropout_res_dob_cbf.mcap"

# 3. Protocol faults on DOB-CBF: wrong-length POSE, unknown ids, a NaN yaw rate
#    (long enough to go stale) and finally the car's own e-stop button.
resdob hil run --interface virtual --emulate --method dob-cbf --duration 10 \
  --fault-wrong-dlc-s 2.0 2.06 --fault-unknown-id-s 3.0 4.0 --fault-nan-yaw-s 5.0 5.3 \
  --no-latch-estop --recover-periods 30 --fault-estop-at-s 8.5 \
  --record "$out/faults_dob_cbf.mcap"

# 4. Online residual learning through the harness (RES-DOB-CBF, an update every
#    10 measurements): replay re-runs the same updates.
resdob hil run --interface virtual --emulate --method res-dob-cbf --duration 8 --train-every 10 \
  --record "$out/train_res_dob_cbf.mcap"

# 5. On-car PPO-Lagrangian training as in the paper: a policy pre-trained in the
#    simulated arena ignoring the hazard (ppo-lag, multiplier held at 0; a tiny,
#    seeded, deterministic run) keeps training through the harness with the
#    multiplier on (an update every 100 decisions) while RES-DOB-CBF filters it
#    and the residual learns online. Replay re-runs observer, residual and filter.
pre=ci/.pretrain
resdob train --robot f110 --task arena --method ppo-lag --ppo-lagrange-fixed --ppo-lagrange-init 0 --backend drake --steps 400 --num-envs 1 \
  --rollout-steps 200 --episode-length 200 --ppo-minibatch-size 256 --ppo-update-epochs 10 --out "$pre" --overwrite > /dev/null
resdob hil run --interface virtual --emulate --method res-dob-cbf --duration 8 --train-every 10 \
  --policy "checkpoint:$pre/last.pt" --train --update-every 100 \
  --record "$out/train_policy_res_dob_cbf.mcap"
rm -rf "$pre"

ls -l "$out"
