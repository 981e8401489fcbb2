#!/usr/bin/env bash
# Install everything the tests need on a fresh Debian machine, then run lint, types and tests.
#
#   bash dev/test.sh            the whole suite, as CI runs it (.ci/run)
#   bash dev/test.sh --quick    the quick tier: no MediaWiki, browser, torch or slow tests
#   bash dev/test.sh [--quick] ARGS...   ARGS go to pytest (-k NAME, a file, -x ...)
#   DOPPEL_TEST_WORKERS=0 bash dev/test.sh ...   no parallel workers (a debugger, -s)
#
# Debian packages: a real MediaWiki + PHP for the crawler tests (no apache2: micro-httpd and
# php-cgi satisfy the package's dependencies), Chromium and its driver for the report and
# review pages; the quick tier needs none of them. Python packages: into .venv, reinstalled
# only when pyproject.toml changed since the last install.
set -euo pipefail
cd "$(dirname "$0")/.."

QUICK=0
if [ "${1:-}" = "--quick" ]; then
    QUICK=1
    shift
fi

SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
DEB_PACKAGES="mediawiki php-sqlite3 php-gd php-cli php8.2-cgi micro-httpd chromium chromium-driver"
if [ "$QUICK" = 0 ] && ! dpkg -s $DEB_PACKAGES >/dev/null 2>&1; then
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
        $DEB_PACKAGES >/dev/null
fi

PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    # reuse packages the interpreter already has; pip installs what is missing or too old
    "$PY" -m venv --system-site-packages .venv
fi
STAMP=.venv/.doppel-installed
WANT="$(sha1sum pyproject.toml | cut -d' ' -f1)"
if [ "$(cat "$STAMP" 2>/dev/null)" != "$WANT" ]; then
    # torch first, pinned to the CPU build (any other torch pulls a multi-GB CUDA build),
    # then the package with its test and LoFTR extras
    .venv/bin/python -m pip install -q --disable-pip-version-check torch==2.13.0
    .venv/bin/python -m pip install -q --disable-pip-version-check -e '.[test,loftr]'
    echo "$WANT" >"$STAMP"
fi

# the judges (ruff, mypy and what mypy reads), pinned in dev/lint.txt, in a venv of their own
# that sees nothing of the interpreter's packages: the verdict is the same on every machine
LINT_STAMP=.venv-lint/.doppel-installed
LINT_WANT="$(sha1sum dev/lint.txt | cut -d' ' -f1)"
if [ "$(cat "$LINT_STAMP" 2>/dev/null)" != "$LINT_WANT" ]; then
    rm -rf .venv-lint
    "$PY" -m venv .venv-lint
    .venv-lint/bin/python -m pip install -q --disable-pip-version-check -r dev/lint.txt
    echo "$LINT_WANT" >"$LINT_STAMP"
fi
.venv-lint/bin/python -m ruff check .
.venv-lint/bin/python -m ruff format --check .
.venv-lint/bin/python -m mypy

# in parallel, a worker a core (DOPPEL_TEST_WORKERS=0: in this process); tests of one server
# share a worker (tests/conftest.py)
PYTEST=(.venv/bin/python -m pytest -q -p no:benchmark --durations=15
        -n "${DOPPEL_TEST_WORKERS:-auto}" --maxprocesses=4 --dist loadgroup)
if [ "$QUICK" = 1 ]; then
    "${PYTEST[@]}" -m "not mediawiki and not browser and not torch and not slow" "$@"
else
    DOPPEL_REQUIRE_WIKI=1 "${PYTEST[@]}" "$@"
fi
