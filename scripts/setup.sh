#!/usr/bin/env bash
# Installs everything passivity-cbf and its tests need on a machine that has only Python:
# the package with its test extra (pip) and, for the browser tests, Debian's chromium and fonts.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v chromium >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium fonts-liberation >/dev/null
    else
        echo "setup: chromium not found and apt-get unavailable (or not root): browser tests will be skipped" >&2
    fi
fi

python3 -m pip install --quiet --disable-pip-version-check -e ".[test]"
echo "setup: done (passivity-cbf $(python3 -c 'import importlib.metadata as m; print(m.version("passivity-cbf"))'))"
