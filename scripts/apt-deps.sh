#!/usr/bin/env bash
# Sourced by the test-dependency scripts (browser-deps.sh, ros1-deps.sh): install Debian packages
# the tests need when they are missing, or say why not.
#   apt_deps NAME WHAT "PACKAGES" [--required]
# The caller defines `have` (0: installed). Nothing when `have` holds; else apt-get (as root or
# through sudo), then `have` again. A failure exits 1 with --required (CI), else says the tests
# of WHAT will be skipped and exits 0.
apt_deps() {
    local name=$1 what=$2 packages=$3 required=0
    [ "${4:-}" = "--required" ] && required=1
    have && exit 0
    fail() {
        echo "$name: $*" >&2
        if [ "$required" -eq 1 ]; then exit 1; fi
        echo "$name: the $what tests will be skipped" >&2
        exit 0
    }
    command -v apt-get >/dev/null 2>&1 || fail "no apt-get: install Debian's $packages by hand"
    local sudo=""
    if [ "$(id -u)" -ne 0 ]; then
        command -v sudo >/dev/null 2>&1 || fail "not root and no sudo: cannot install $packages"
        sudo="sudo"
    fi
    echo "installing system packages: $packages (for the $what tests)"
    $sudo apt-get update -qq || fail "apt-get update failed"
    # shellcheck disable=SC2086
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq $packages >/dev/null || fail "apt-get install failed"
    have || fail "installed, but still missing: $packages"
}
