#!/usr/bin/env bash
# Creates (or refreshes) the project's Python environment in .venv: the pinned CPU-only packages of
# training/requirements.txt, the `asyncshield_train` package (training/), and the Rust simulator extension
# `asyncshield_env` (crates/py) built with maturin. Idempotent: when the requirements did not change it skips
# pip entirely, and cargo's incremental build makes an unchanged extension a few-second no-op.
#
# The extension uses cargo's dev profile, so it shares every compiled dependency with `scripts/test-all`, but
# with our own crates (sim, core, netem, py) at opt-level 3: the simulator's hot loop is then as fast as in a
# release build without a second release build of tract and friends.
#
# Usage: scripts/setup-python.sh
# Environment: PYTHON (interpreter to create the venv with, default python3.11 then python3),
#              CARGO_TARGET_DIR (reused when set, like scripts/test-all does).
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "$#" -ne 0 ]; then
  echo "setup-python.sh: takes no arguments" >&2
  exit 2
fi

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

opt=()
for crate in asyncshield-sim asyncshield-core asyncshield-netem asyncshield-py; do
  for setting in opt-level=3 debug-assertions=false overflow-checks=false; do
    opt+=(--config "profile.dev.package.$crate.$setting")
  done
done
echo "setup-python: building the asyncshield_env extension"
VIRTUAL_ENV="$PWD/$venv" PATH="$PWD/$venv/bin:$PATH" \
  "$venv/bin/maturin" develop --quiet --profile dev --manifest-path crates/py/Cargo.toml "${opt[@]}"
