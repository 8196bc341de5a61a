#!/usr/bin/env bash
# Sets up everything hdreprel needs on a fresh Debian machine: SWI-Prolog (apt, when swipl is
# missing), a virtual environment, and the Python packages. Safe to run again.
#   VENV        where the virtual environment goes (default .venv)
#   PYTHON      the interpreter that creates it (default python3)
#   TORCH_SPEC  the torch requirement (default torch==2.13.0, the CPU wheel on this machine)
set -euo pipefail
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}

if ! command -v swipl >/dev/null 2>&1; then
    if [ "$(id -u)" -ne 0 ]; then
        echo "bootstrap: swipl (SWI-Prolog >= 9.0) is missing and installing it needs root:" >&2
        echo "  sudo apt-get install -y --no-install-recommends swi-prolog-nox" >&2
        exit 1
    fi
    echo "bootstrap: installing SWI-Prolog (swi-prolog-nox) with apt-get"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends swi-prolog-nox >/dev/null
fi
swipl --version

if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
# torch first, pinned, so the package's torch>=2.2 is already met and no CUDA build is pulled.
"$VENV/bin/python" -m pip install -q "$TORCH_SPEC"
"$VENV/bin/python" -m pip install -q -e ".[dev,plots,baselines]"
"$VENV/bin/python" -c "import torch, gymnasium, pyswip; print('bootstrap: torch', torch.__version__, '| gymnasium', gymnasium.__version__)"
