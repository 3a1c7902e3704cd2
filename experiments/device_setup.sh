# Sourced at the start of every device-machine command (see ../shared/DEVICE.md):
# installs the carried wheels (.whl/, or the folder named by AGPO_WHEELS) into /tmp/site and
# puts the source tree on PYTHONPATH.
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
  --target /tmp/site "${AGPO_WHEELS:-.whl}"/*.whl || return 1
export PYTHONPATH=/tmp/site:$PWD MUJOCO_GL=egl PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
python3 -c "import jax; print('jax', jax.__version__, jax.devices())" | tee -a "$OUT/gpu.txt"
