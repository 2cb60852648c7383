#!/usr/bin/env bash
# Create/refresh the repo venv (.venv): pinned deps + editable workspace packages.
# Idempotent: a stamp (.venv/.dsn_nav_stamp) holds a hash of every input; when it matches,
# nothing is done. Delete .venv (or the stamp) to force a rebuild.
set -euo pipefail

# shellcheck source=scripts/env.sh
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "${REPO_ROOT}"

BASE_PYTHON="${BASE_PYTHON:-python3.11}"
STAMP="${VENV}/.dsn_nav_stamp"

log() { printf '[setup] %s\n' "$*"; }
trap 'log "FAILED (line ${LINENO}); the stamp was not written, rerun after fixing."' ERR

shopt -s nullglob
PKG_DIRS=()
for setup_py in ros2_ws/src/*/setup.py; do
  PKG_DIRS+=("$(dirname "${setup_py}")")
done

# Every input that changes what ends up in the venv. config/*.yaml names are included because
# setup.py globs them into data_files (their contents are symlinked, so edits need no rerun).
compute_hash() {
  {
    "${BASE_PYTHON}" --version 2>&1
    sha256sum requirements.txt constraints.txt scripts/setup.sh scripts/link_ament_data_files.py
    local d f
    for d in "${PKG_DIRS[@]}"; do
      for f in "${d}/setup.py" "${d}/setup.cfg" "${d}/package.xml"; do
        if [[ -f "${f}" ]]; then sha256sum "${f}"; fi
      done
      for f in "${d}"/config/*.yaml; do echo "config ${f}"; done
    done
  } | sha256sum | cut -d' ' -f1
}

want="$(compute_hash)"
if [[ -x "${PY}" && -f "${STAMP}" && "$(cat "${STAMP}")" == "${want}" ]]; then
  log "venv ${VENV} is up to date (stamp ${want:0:12}); nothing to do."
  exit 0
fi

if [[ ! -x "${PY}" ]]; then
  log "creating venv ${VENV} with ${BASE_PYTHON}"
  "${BASE_PYTHON}" -m venv "${VENV}"
else
  log "venv ${VENV} exists; refreshing it (stamp missing or out of date)"
fi
rm -f "${STAMP}"

log 'installing pinned requirements (requirements.txt + constraints.txt) and setuptools'
"${PY}" -m pip install --quiet -r requirements.txt -c constraints.txt setuptools

if ((${#PKG_DIRS[@]})); then
  log "installing workspace packages editable (--no-deps --no-build-isolation): ${PKG_DIRS[*]}"
  editable_args=()
  for d in "${PKG_DIRS[@]}"; do editable_args+=(-e "${d}"); done
  # compat mode puts each package directory on sys.path (a .pth file), so modules and
  # subpackages added later are importable without reinstalling; the default finder mode
  # freezes the module list at install time.
  "${PY}" -m pip install --quiet --no-deps --no-build-isolation \
    --config-settings editable_mode=compat "${editable_args[@]}"

  # pip install -e drops data_files (ament index marker, package.xml, config/*.yaml).
  log "linking ament data_files into ${VENV}"
  "${PY}" scripts/link_ament_data_files.py "${VENV}" "${PKG_DIRS[@]}"

  log 'checking that ament_index_python finds every workspace package'
  names=()
  for d in "${PKG_DIRS[@]}"; do names+=("$(basename "${d}")"); done
  "${PY}" - "${names[@]}" <<'PYEOF'
import sys

from ament_index_python.packages import get_package_share_directory

for name in sys.argv[1:]:
    print(f'[setup]   {name}: {get_package_share_directory(name)}')
PYEOF
else
  log 'no workspace packages found under ros2_ws/src/*/setup.py'
fi

log 'pip check'
"${PY}" -m pip check

echo "${want}" > "${STAMP}"
log "done; wrote stamp ${want:0:12} to ${STAMP}"
