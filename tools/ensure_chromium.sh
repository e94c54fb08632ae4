#!/usr/bin/env bash
# Make sure a headless-capable Chromium is on PATH (used by tests/test_report.py).
# Idempotent: does nothing when `chromium` (or chromium-browser / google-chrome) is already
# installed. Otherwise installs Debian's `chromium` package with apt-get, via sudo when not root.
# Prints the browser's path on success; exits 1 with a message on stderr when it cannot install.
set -euo pipefail

find_browser() {
    local name
    for name in chromium chromium-browser google-chrome google-chrome-stable; do
        if command -v "$name" >/dev/null 2>&1; then
            command -v "$name"
            return 0
        fi
    done
    return 1
}

if browser=$(find_browser); then
    echo "$browser"
    exit 0
fi

fail() {
    echo "ensure_chromium: $*" >&2
    echo "ensure_chromium: install Debian's chromium package by hand" \
        "(apt-get install chromium), or set REPORT_SKIP_BROWSER=1 to skip the browser test." >&2
    exit 1
}

command -v apt-get >/dev/null 2>&1 || fail "no chromium on PATH and no apt-get to install it"

if [ "$(id -u)" -eq 0 ]; then
    as_root=()
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    as_root=(sudo -n)
else
    fail "no chromium on PATH; installing it needs root and passwordless sudo is not available"
fi

log=$(mktemp)
trap 'rm -f "$log"' EXIT
export DEBIAN_FRONTEND=noninteractive
echo "ensure_chromium: installing Debian's chromium package (apt-get)..." >&2
if ! "${as_root[@]}" apt-get update -q >"$log" 2>&1; then
    tail -n 5 "$log" >&2
    fail "apt-get update failed (no reachable package mirror?)"
fi
if ! "${as_root[@]}" apt-get install -y -q --no-install-recommends chromium >"$log" 2>&1; then
    tail -n 10 "$log" >&2
    fail "apt-get install chromium failed"
fi
browser=$(find_browser) || fail "apt-get installed chromium but no chromium binary is on PATH"
echo "$browser"
