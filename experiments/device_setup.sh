# Sourced at the start of every device-machine command (see ../shared/DEVICE.md):
# installs the carried wheels (.whl/, or the folder named by AGPO_WHEELS) into /tmp/site and
# puts the source tree on PYTHONPATH. JAX keeps its compiled programs in /tmp/jax_cache,
# which lives as long as the machine stays warm. On the CPU, a cell run again compiled in a
# third of the time, and another Table 3 cell of the same method in two thirds
# (experiments/results/cpu_measurements.md, session 20).
# A compile cache brought back from an earlier machine (a tar of its cache folder, copied
# from $OUT to .carry/jax_cache.tgz and carried) seeds a fresh machine's cache folder,
# so a resumed cell need not compile again. Untried: JAX keys each entry by the program, the
# jax version and the device topology, so entries from another card (perhaps from another
# machine of the same card) are misses, not errors.
export JAX_COMPILATION_CACHE_DIR="${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}"
_agpo_cache_tgz="${AGPO_JAX_CACHE_TGZ:-.carry/jax_cache.tgz}"
if [ -f "$_agpo_cache_tgz" ] && [ ! -d "$JAX_COMPILATION_CACHE_DIR" ]; then
  mkdir -p "$JAX_COMPILATION_CACHE_DIR" && \
    tar xzf "$_agpo_cache_tgz" --strip-components=1 -C "$JAX_COMPILATION_CACHE_DIR" || return 1
fi
unset _agpo_cache_tgz
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
  --target /tmp/site "${AGPO_WHEELS:-.whl}"/*.whl || return 1
export PYTHONPATH=/tmp/site:$PWD MUJOCO_GL=egl PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
python3 -c "import jax; print('jax', jax.__version__, jax.devices())" | tee -a "$OUT/gpu.txt"
