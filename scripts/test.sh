#!/usr/bin/env bash
# Lint, type-check and test dsn_nav. Extra arguments are passed to pytest:
#   bash scripts/test.sh -k estimator -x
set -euo pipefail

# shellcheck source=scripts/env.sh
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "${REPO_ROOT}"

header() { printf '\n===== %s =====\n' "$*"; }
failed=()

header 'setup (scripts/setup.sh)'
bash scripts/setup.sh

# Lint every directory that holds Python (ruff itself skips .venv and the excludes).
header 'ruff check'
ruff_paths=()
for p in ros2_ws/src tests scripts; do
  if [[ -n "$(find "${p}" -name '*.py' -print -quit 2>/dev/null)" ]]; then ruff_paths+=("${p}"); fi
done
if ((${#ruff_paths[@]})); then
  echo "+ ruff check ${ruff_paths[*]}"
  "${VENV}/bin/ruff" check "${ruff_paths[@]}" || failed+=('ruff')
else
  echo 'no Python files to lint'
fi

header 'mypy'
# Every workspace package (ros2_ws/src/<pkg>/<pkg>/ with Python modules); dsn_core under the
# stricter override in pyproject.toml.
mypy_paths=()
for pkg_dir in ros2_ws/src/*/; do
  mod="${pkg_dir}$(basename "${pkg_dir}")"
  if [[ -n "$(find "${mod}" -name '*.py' -print -quit 2>/dev/null)" ]]; then
    mypy_paths+=("${mod}")
  fi
done
mypy_paths+=(scripts/link_ament_data_files.py)
echo "+ mypy ${mypy_paths[*]}"
"${PY}" -m mypy "${mypy_paths[@]}" || failed+=('mypy')

header 'pytest'
echo "+ python -m pytest tests -q $*"
rc=0
"${PY}" -m pytest tests -q "$@" || rc=$?
if ((rc == 5)); then
  echo 'pytest: NO TESTS WERE COLLECTED (exit 5); counting this as a failure.'
  failed+=('pytest (no tests collected)')
elif ((rc != 0)); then
  failed+=("pytest (exit ${rc})")
fi

header 'summary'
if ((${#failed[@]})); then
  printf 'FAILED: %s\n' "${failed[@]}"
  exit 1
fi
echo 'all stages passed'
