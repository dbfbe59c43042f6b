#!/usr/bin/env bash
# One device call's worth of the GPU runs the open issues wait for, in order of value, each resumable:
#   1. the active2d scaling against a fair jax-md (issue 26), if A2D_S > 0 (seconds; a complete table in ~4 min);
#   2. the ant world's speed against batch (issue 23), if ANTS_S > 0: MJX's JAX implementation, its Warp
#      implementation once every part of .gpuwarp/warp.txz has been carried (benchmarks/pack_warp.py) and C MuJoCo's
#      rollout on all cores, in the same run ($OUT/ants_speed.jsonl; ANTS_CONFIGS, default "after after_pairs4"),
#      and with Warp, its agreement with C MuJoCo ($OUT/ants_agree.jsonl);
#   3. the hole-avoidance paper evolution on physics holes (issue 20), for the HA_S seconds left, resumed from
#      .gpurun/ha when that folder travelled back in (carry it) and returned as $OUT/ha.tgz;
#   3b. the same evolution under the footnote-4 count of the exploration term (task.zones_full=6), if HA6_S > 120,
#      in .gpurun/ha6, returned as $OUT/ha6.tgz (carry .gpurun/ha6 back in to resume);
#   4. the Morphobots' T_1/2 against N at N = 4096 and 8192 (issue 21, Fig. 6G-H), if MSC_S > 60: the committed
#      CPU run (N = 64 ... 2048, benchmarks/results/morphobots_scaling) resumed in .gpurun/msc, each size written
#      when it is done; a size cut short leaves its state there (morphobots_scaling_N<n>.partial.npz), which the
#      next call continues when .gpurun/msc is unpacked from $OUT/msc.tgz and carried. Returned as $OUT/msc.tgz.
# Runs in the repository root of the device machine, with .gpusite carried (built by benchmarks/pack_gpusite.sh:
# site.txz, mujoco, mujoco-mjx and trimesh unpacked for Python 3.12; jax_md's wheel) and, for Warp, .gpuwarp
# (benchmarks/pack_warp.py --no-split).
# Usage: A2D_S=200 ANTS_S=200 HA_S=190 HA6_S=0 MSC_S=0 bash benchmarks/gpu_chunk.sh
# Size: a device call carries at most 64 MiB; the tracked files are 57.1 MiB (2026-12-18, late), 55 of them under
# benchmarks/results, and with .gpusite (5.8 MiB) a call was refused as too large. So leave benchmarks/results
# behind for every call (only step 4 reads it, and it can start from a copy in .gpurun/msc), and commit nothing
# meanwhile: git rm -r -q --cached benchmarks/results; echo /benchmarks/results/ >>.git/info/exclude;
# for MSC_S also: cp -r benchmarks/results/morphobots_scaling .gpurun/msc, and carry .gpurun/msc with .gpusite;
# afterwards: git reset -q -- benchmarks/results, and drop that line from .git/info/exclude. Then Warp whole
# (53.0 MiB) and .gpusite (5.8 MiB) fit one call too.
set -u
A2D_S=${A2D_S:-0}
ANTS_S=${ANTS_S:-0}
HA_S=${HA_S:-0}
HA6_S=${HA6_S:-0}
MSC_S=${MSC_S:-0}
OUT=${OUT:-/tmp/out}
mkdir -p /tmp/site "$OUT"
python3 -c "import tarfile; tarfile.open('.gpusite/site.txz').extractall('/tmp/site')" || exit 1
# Warp comes whole (.gpuwarp/warp.txz, pack_warp.py --no-split: it fits one call beside .gpusite/site.txz and a
# tree without benchmarks/results), or in parts over consecutive calls: keep each part, unpack once all match
impls=jax
if [ -f .gpuwarp/warp.txz ] && [ ! -d /tmp/site/warp ]; then
  python3 -c "import tarfile; tarfile.open('.gpuwarp/warp.txz').extractall('/tmp/site')"
fi
mkdir -p .gpurun/warp
cp .gpuwarp*/warp.txz.part* .gpuwarp*/warp.txz.sha256 .gpurun/warp/ 2>/dev/null
if [ -f .gpurun/warp/warp.txz.sha256 ] && [ ! -d /tmp/site/warp ]; then
  (cd .gpurun/warp && cat $(ls warp.txz.part* | sort -V) >/tmp/warp.txz && cd /tmp && \
    sha256sum -c "$OLDPWD/warp.txz.sha256" --quiet) && \
    python3 -c "import tarfile; tarfile.open('/tmp/warp.txz').extractall('/tmp/site')"
  ls .gpurun/warp
fi
[ -d /tmp/site/warp ] && impls="jax warp"
echo "MJX implementations: $impls"
export PYTHONUNBUFFERED=1 EVOJAX_SWARM_CACHE=$PWD/.gpurun/xla PYTHONPATH=/tmp/site:$PWD WARP_CACHE_PATH=$PWD/.gpurun/warp_kernels
nvidia-smi -L
if [ "$A2D_S" -gt 0 ]; then
  PYTHONPATH=$PYTHONPATH:.gpusite/jax_md-0.2.29-py3-none-any.whl timeout "$A2D_S" python3 benchmarks/active2d_scaling.py \
    --sizes 512 2048 8192 --batches 16x8192 64x8192 --impls grid jax-md --force-passes windowed fused \
    --force-chunks default all --capacity 3 --jax-md-settings OrderedSparse Dense:0.25:1.5 \
    --jax-md-vmap-max-batch 16 --work 2e8 --repeats 3 --tag fair --out "$OUT" >"$OUT/a2d.log" 2>&1
  echo "active2d: rc $?"; tail -5 "$OUT/a2d.log"
fi
if [ "$ANTS_S" -gt 0 ]; then
  timeout "$ANTS_S" python3 benchmarks/mjx_ants.py speed --config ${ANTS_CONFIGS:-after after_pairs4} --impl $impls \
    --batches 640 2560 5120 --n-control 100 --out "$OUT/ants_speed.jsonl" >"$OUT/ants.log" 2>&1
  echo "ants: rc $?"; tail -3 "$OUT/ants.log"
  if [ "$impls" = "jax warp" ]; then
    # Warp's CG 4 / 4 is further from the converged physics than JAX's (mjx_ants agree on the CPU); at 8 / 8 it is as
    # near as JAX's 4 / 4: time both implementations there too, then their agreement with C MuJoCo on this machine
    timeout 110 python3 benchmarks/mjx_ants.py speed --config after --impl jax warp --iterations 8 --ls-iterations 8 \
      --batches 640 5120 --n-control 100 --no-c --out "$OUT/ants_speed.jsonl" >>"$OUT/ants.log" 2>&1
    for s in "" "--iterations 8 --ls-iterations 8"; do
      timeout 70 python3 benchmarks/mjx_ants.py agree --config after --batch 64 $s --out "$OUT/ants_agree.jsonl" \
        >>"$OUT/ants.log" 2>&1
    done
  fi
fi
if [ "$HA_S" -gt 120 ]; then
  if [ -d .gpurun/ha ]; then where=(--resume .gpurun/ha); else where=(--out .gpurun/ha); fi
  timeout "$HA_S" python3 -m evojax_swarm.cli reproduce hole_avoidance --profile paper "${where[@]}" \
    --set budget_s=$((HA_S - 90)) --set chunk=5 --set 'experiment.run=[]' >"$OUT/ha.log" 2>&1
  echo "hole avoidance: rc $?"; tail -30 "$OUT/ha.log"
  tar czf "$OUT/ha.tgz" .gpurun/ha
fi
if [ "$HA6_S" -gt 120 ]; then
  # the same protocol evolved under the footnote-4 reading of the exploration term (task.zones_full=6: the 6 zones
  # a walk from the centre reaches along the corridors are worth F_x = 1), in .gpurun/ha6, returned as $OUT/ha6.tgz
  if [ -d .gpurun/ha6 ]; then where=(--resume .gpurun/ha6); else where=(--out .gpurun/ha6); fi
  timeout "$HA6_S" python3 -m evojax_swarm.cli reproduce hole_avoidance --profile paper "${where[@]}" \
    --set task.zones_full=6 --set budget_s=$((HA6_S - 90)) --set chunk=5 --set 'experiment.run=[]' >"$OUT/ha6.log" 2>&1
  echo "hole avoidance, zones_full=6: rc $?"; tail -30 "$OUT/ha6.log"
  tar czf "$OUT/ha6.tgz" .gpurun/ha6
fi
if [ "$MSC_S" -gt 60 ]; then
  [ -d .gpurun/msc ] || cp -r benchmarks/results/morphobots_scaling .gpurun/msc
  # chunks of 50 s at N = 64 (3200 s simulated at 4096) so that the wall-clock budget is checked often
  timeout "$MSC_S" python3 -m evojax_swarm.cli reproduce morphobots_scaling --resume .gpurun/msc \
    --set 'experiment.sizes=[4096,8192]' --set experiment.chunk=50 \
    --set experiment.max_wall_s_per_size=$((MSC_S - 45)) \
    >"$OUT/msc.log" 2>&1
  echo "morphobots scaling: rc $?"; tail -12 "$OUT/msc.log"
  tar czf "$OUT/msc.tgz" .gpurun/msc
fi
