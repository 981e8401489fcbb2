#!/usr/bin/env bash
# Install everything the tests need on a fresh Debian machine, then run lint and the suite.
# Debian packages: a real MediaWiki + PHP for the crawler tests (no apache2: micro-httpd and
# php-cgi satisfy the package's dependencies), Chromium and its driver for the report page
# test. Python packages: into .venv.
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
DEB_PACKAGES="mediawiki php-sqlite3 php-gd php-cli php8.2-cgi micro-httpd chromium chromium-driver"
if ! dpkg -s $DEB_PACKAGES >/dev/null 2>&1; then
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
        $DEB_PACKAGES >/dev/null
fi

PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    # reuse packages the interpreter already has; pip installs what is missing or too old
    "$PY" -m venv --system-site-packages .venv
fi
# torch first, pinned to the CPU build (any other torch pulls a multi-GB CUDA build), then
# the package with its test and LoFTR extras
.venv/bin/python -m pip install -q --disable-pip-version-check torch==2.13.0
.venv/bin/python -m pip install -q --disable-pip-version-check -e '.[test,loftr]'

.venv/bin/python -m ruff check .
.venv/bin/python -m ruff format --check .
DOPPEL_REQUIRE_WIKI=1 .venv/bin/python -m pytest -q "$@"
