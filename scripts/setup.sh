#!/usr/bin/env bash
# Installs everything passivity-cbf and its tests need on a machine that has only Python: the package with
# its test extra (pip), its compiled controller kernels (numba's on-disk cache) and, for the browser tests,
# Debian's chromium and fonts.
#
# Where: into the active virtual or conda environment if there is one, else into the project's own .venv
# (created here, with Debian's python3-venv installed first when it is missing and we are root). A
# distribution's python3 is "externally managed" (PEP 668): pip must not install into it, and does not.
# scripts/python then runs the interpreter this script installed into.
#
#   bash scripts/setup.sh                 everything: the app, the test extra and chromium (the README's setup)
#   bash scripts/setup.sh --serve-only    the app alone: no test extra, no chromium (the Docker image's)
set -euo pipefail
cd "$(dirname "$0")/.."

serve_only=false
for arg in "$@"; do
    case "$arg" in
        --serve-only) serve_only=true ;;
        -h|--help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "setup: unknown option '$arg' (the one option is --serve-only)" >&2; exit 2 ;;
    esac
done

apt_install() {  # apt_install PACKAGE...: install Debian packages when root with apt-get, else say so
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
    else
        return 1
    fi
}

if ! $serve_only && ! command -v chromium >/dev/null 2>&1; then
    apt_install chromium fonts-liberation \
        || echo "setup: chromium not found and apt-get unavailable (or not root): browser tests will be skipped" >&2
fi

if [ -z "${VIRTUAL_ENV:-}" ] && [ -z "${CONDA_PREFIX:-}" ] && [ ! -x .venv/bin/python ]; then
    echo "setup: creating the project's virtual environment .venv"
    if ! python3 -m venv .venv >/dev/null 2>&1; then  # Debian/Ubuntu ship venv's ensurepip separately
        rm -rf .venv
        apt_install python3-venv || { echo "setup: python3 -m venv failed; install python3-venv (as root: apt-get install python3-venv) and rerun" >&2; exit 1; }
        python3 -m venv .venv
    fi
fi

if $serve_only; then target="."; else target=".[test]"; fi
scripts/python -m pip install --quiet --disable-pip-version-check -e "$target"
echo "setup: compiling the controller kernels (once; ~1.5 min on a fresh install)"
scripts/python -m app.warmup
echo "setup: done (passivity-cbf $(scripts/python -c 'import importlib.metadata as m; print(m.version("passivity-cbf"))') in $(scripts/python -c 'import sys; print(sys.prefix)'))"
