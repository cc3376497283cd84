# Source this file: creates .venv from requirements.txt if it is missing or stale, installs
# this package into it (editable), builds control_msgs into it when no control_msgs is
# importable (scripts/build_interfaces.sh), and exports AMENT_PREFIX_PATH so rclpy finds the
# ament index and the message definitions under .venv/share.
_mc_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_mc_venv="${MC_VENV:-$_mc_root/.venv}"
_mc_stamp="$_mc_venv/.mc-installed"
_mc_python="${PYTHON:-python3.11}"
command -v "$_mc_python" >/dev/null 2>&1 || _mc_python=python3
if [ ! -x "$_mc_venv/bin/python" ]; then
  echo "[env] creating $_mc_venv with $($_mc_python --version)" >&2
  "$_mc_python" -m venv "$_mc_venv" || return 1
fi
if [ ! -f "$_mc_stamp" ] || [ "$_mc_root/requirements.txt" -nt "$_mc_stamp" ] || [ "$_mc_root/setup.py" -nt "$_mc_stamp" ]; then
  echo "[env] installing requirements.txt and motion_control into $_mc_venv" >&2
  "$_mc_venv/bin/python" -m pip install -q --disable-pip-version-check -r "$_mc_root/requirements.txt" || return 1
  "$_mc_venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps -e "$_mc_root" || return 1
  touch "$_mc_stamp"
fi
# control_msgs: the machine's own if the venv imports one, else built from interfaces/ (once;
# a stamp says when the build is current)
MC_VENV="$_mc_venv" bash "$_mc_root/scripts/build_interfaces.sh" --if-needed || return 1
# the control loop's numba kernels into their on-disk cache (again whenever kernels.py changed), so
# no controller compiles at start
_mc_kernels="$_mc_root/motion_control/core/kernels.py"
if [ ! -f "$_mc_venv/.mc-kernels" ] || [ "$_mc_kernels" -nt "$_mc_venv/.mc-kernels" ] || [ "$_mc_stamp" -nt "$_mc_venv/.mc-kernels" ]; then
  "$_mc_venv/bin/python" -m motion_control.core.warm >&2 || return 1
  touch "$_mc_venv/.mc-kernels"
fi
unset _mc_kernels
export VIRTUAL_ENV="$_mc_venv"
export PATH="$_mc_venv/bin:$PATH"
export AMENT_PREFIX_PATH="$_mc_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
unset _mc_root _mc_venv _mc_stamp _mc_python
