#!/usr/bin/env bash
# Creates (or refreshes) the project's Python environment in .venv: the pinned CPU-only packages of
# training/requirements.txt, the `asyncshield_train` package (training/), and the Rust simulator extension
# `asyncshield_env` (crates/py) built with maturin. Idempotent: when the requirements did not change it skips
# pip entirely, and cargo's incremental build makes an unchanged extension a few-second no-op.
#
# Usage: scripts/setup-python.sh [--release]
#   --release   build the extension optimised (what training wants; the tests are fine without it)
# Environment: PYTHON (interpreter to create the venv with, default python3.11 then python3),
#              CARGO_TARGET_DIR (reused when set, like scripts/test-all does).
set -euo pipefail
cd "$(dirname "$0")/.."

profile_flag=()
for arg in "$@"; do
  case "$arg" in
    --release) profile_flag=(--release) ;;
    *) echo "setup-python.sh: unknown argument '$arg' (expected --release)" >&2; exit 2 ;;
  esac
done

export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/asyncshield/target}"
python="${PYTHON:-$(command -v python3.11 || command -v python3)}"
venv=.venv
stamp="$venv/.requirements.sha256"
want="$(sha256sum training/requirements.txt | cut -d' ' -f1)"

if [ ! -x "$venv/bin/python" ]; then
  echo "setup-python: creating $venv with $("$python" --version)"
  "$python" -m venv "$venv"
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup-python: installing training/requirements.txt"
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  "$venv/bin/python" -m pip install --quiet -r training/requirements.txt
  echo "$want" > "$stamp"
fi

# The training package is plain source: a .pth entry makes it importable without a build step.
site="$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
echo "$PWD/training" > "$site/asyncshield_train.pth"

echo "setup-python: building the asyncshield_env extension ${profile_flag[*]:-(dev profile)}"
VIRTUAL_ENV="$PWD/$venv" PATH="$PWD/$venv/bin:$PATH" \
  "$venv/bin/maturin" develop --quiet --manifest-path crates/py/Cargo.toml "${profile_flag[@]}"
