# Source this to use the workspace: `source scripts/env.sh`.
# Puts the venv first on PATH and, for the wheels-based ROS 2, sets the
# variables the wheels need (quirk 2: rosidl finds its type supports through
# AMENT_PREFIX_PATH), then sources install/setup.bash (unless --no-install).
_hipwalk_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
_hipwalk_venv=${HIPWALK_VENV:-$_hipwalk_root/.venv}
export VIRTUAL_ENV=$_hipwalk_venv
export PATH=$_hipwalk_venv/bin:$PATH
if [ "${ROS_DISTRO:-}" != "jazzy" ]; then
  case ":${AMENT_PREFIX_PATH:-}:" in *":$_hipwalk_venv:"*) ;; *)
    export AMENT_PREFIX_PATH=$_hipwalk_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH};; esac
  case ":${CMAKE_PREFIX_PATH:-}:" in *":$_hipwalk_venv:"*) ;; *)
    export CMAKE_PREFIX_PATH=$_hipwalk_venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH};; esac
fi
# Byte code outside the source tree: the build stamp watches src/ (and
# colcon's --symlink-install runs the sources in place).
export PYTHONPYCACHEPREFIX=${PYTHONPYCACHEPREFIX:-$_hipwalk_root/build/pycache}
# Compiled numeric kernels are cached here between processes (see hipwalk_control/core/kernel.py).
export NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$_hipwalk_root/build/numba_cache}
if [ "${1:-}" != "--no-install" ] && [ -f "$_hipwalk_root/install/setup.bash" ]; then
  # shellcheck disable=SC1091
  source "$_hipwalk_root/install/setup.bash"
fi
unset _hipwalk_root _hipwalk_venv
