#!/usr/bin/env bash
# The browser the app's browser tests drive (tests/test_browser.py): Debian's chromium, used by
# Playwright through executable_path (`playwright install` cannot download browsers here).
# ≈30 s and ≈500 MB when it is missing; nothing when /usr/bin/chromium is there.
#   bash scripts/browser-deps.sh             install if missing and possible; else say so (the tests skip)
#   bash scripts/browser-deps.sh --required  the same, but fail if it cannot be installed (CI)
set -euo pipefail
required=0
[ "${1:-}" = "--required" ] && required=1
[ -x /usr/bin/chromium ] && exit 0
fail() {
    echo "browser-deps: $*" >&2
    if [ "$required" -eq 1 ]; then exit 1; fi
    echo "browser-deps: the browser tests will be skipped" >&2
    exit 0
}
command -v apt-get >/dev/null 2>&1 || fail "no apt-get: install chromium at /usr/bin/chromium by hand"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null 2>&1 || fail "not root and no sudo: cannot install chromium"
    SUDO="sudo"
fi
echo "installing system package: chromium (for the browser tests)"
$SUDO apt-get update -qq || fail "apt-get update failed"
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null || fail "apt-get install chromium failed"
[ -x /usr/bin/chromium ] || fail "chromium installed but /usr/bin/chromium is missing"
