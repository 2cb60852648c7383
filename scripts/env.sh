# shellcheck shell=bash
# Environment for dsn_nav scripts. Source it, do not execute it:
#   source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
# Sets REPO_ROOT, VENV, PY and the variables rclpy wheels and ament_index_python need.

REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${REPO_ROOT}/.venv"
PY="${VENV}/bin/python"
export REPO_ROOT VENV PY

export VIRTUAL_ENV="${VENV}"
# ament_index_python looks for share/ament_index under every prefix listed here; the ROS wheels
# and our workspace packages (see scripts/link_ament_data_files.py) install into the venv prefix.
export AMENT_PREFIX_PATH="${VENV}"
export PATH="${VENV}/bin:${PATH}"
export PYTHONUNBUFFERED=1
export PIP_DISABLE_PIP_VERSION_CHECK=1
