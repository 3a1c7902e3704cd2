#!/usr/bin/env bash
# Issue 3's check: our PPO on halfcheetah (mjx), Brax's reference settings (the preset),
# 3 vmapped seeds, 20M env steps per seed. Run on the device machine after device_setup.sh.
# Usage: experiments/ppo_halfcheetah.sh OUTDIR [extra CLI flags]
set -u
out=${1:?outdir}; shift
python3 -m agpo_jax.train --env halfcheetah --method ppo --seeds 3 --steps 20000000 \
  --out /tmp/ppo_hc --no-checkpoint --no-plot "$@" 2>&1 | grep -v -i warn | tee "$out/ppo_halfcheetah.log"
cp /tmp/ppo_hc/metrics.csv "$out/ppo_halfcheetah_metrics.csv" 2>/dev/null
cp /tmp/ppo_hc/config.json "$out/ppo_halfcheetah_config.json" 2>/dev/null
