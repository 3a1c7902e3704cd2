# Sourced at the start of every device-machine command (see ../shared/DEVICE.md):
# installs the carried wheels (.whl/, or the folder named by AGPO_WHEELS) into /tmp/site and
# puts the source tree on PYTHONPATH. JAX keeps its compiled programs in /tmp/jax_cache,
# which lives as long as the machine stays warm. On the CPU, a cell run again compiled in a
# third of the time, and another Table 3 cell of the same method in two thirds
# (experiments/results/cpu_measurements.md, session 20).
# A compile cache brought back from an earlier machine (tar of /tmp/jax_cache copied from $OUT
# to .carry/jax_cache.tgz and carried) seeds a fresh machine's, so a resumed cell need not
# compile again. Untried: JAX keys each entry by the program, the jax version and the device
# topology, so entries from another card (perhaps from another machine of the same card)
# are misses, not errors.
if [ -f "${AGPO_JAX_CACHE_TGZ:-.carry/jax_cache.tgz}" ] && [ ! -d /tmp/jax_cache ]; then
  tar xzf "${AGPO_JAX_CACHE_TGZ:-.carry/jax_cache.tgz}" -C /tmp || return 1
fi
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
  --target /tmp/site "${AGPO_WHEELS:-.whl}"/*.whl || return 1
export PYTHONPATH=/tmp/site:$PWD MUJOCO_GL=egl PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false \
  JAX_COMPILATION_CACHE_DIR="${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
python3 -c "import jax; print('jax', jax.__version__, jax.devices())" | tee -a "$OUT/gpu.txt"
