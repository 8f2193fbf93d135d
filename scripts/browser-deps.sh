#!/usr/bin/env bash
# The browser the app's browser tests drive (tests/app/test_browser.py): Debian's chromium, used
# by Playwright through executable_path (`playwright install` cannot download browsers here).
# ≈30 s and ≈500 MB when it is missing; nothing when /usr/bin/chromium is there.
#   bash scripts/browser-deps.sh             install if missing and possible; else say so (the tests skip)
#   bash scripts/browser-deps.sh --required  the same, but fail if it cannot be installed (CI)
set -euo pipefail
# shellcheck source=scripts/apt-deps.sh
source "$(dirname "$0")/apt-deps.sh"
have() { [ -x /usr/bin/chromium ]; }
apt_deps browser-deps browser chromium "${1:-}"
