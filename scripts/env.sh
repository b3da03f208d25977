# Source this file to use the workspace: the venv plus the colcon install (ament index, PYTHONPATH).
_us_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck disable=SC1091
source "$_us_root/.venv/bin/activate"
# colcon's setup scripts read unset variables; relax nounset while sourcing them.
case $- in *u*) _us_nounset=1; set +u;; *) _us_nounset=0;; esac
# shellcheck disable=SC1091
source "$_us_root/ros2_ws/install/setup.bash"
[ "$_us_nounset" = 1 ] && set -u
export US_SCAN_ROOT="$_us_root"
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export PYTHONDONTWRITEBYTECODE=1
# Compiled C kernels (the confidence map's Cholesky, built on first use) stay inside the checkout.
export US_PERCEPTION_CACHE=${US_PERCEPTION_CACHE:-$_us_root/.cache/us_perception}
unset _us_root _us_nounset
# Small dense matrices everywhere (ProMP, IK): threaded OpenBLAS only adds contention on 2 cores.
export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}
# torch's OpenMP threads busy-wait by default, which starves the other nodes on 2 shared cores.
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
