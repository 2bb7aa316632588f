#!/usr/bin/env bash
# Installs the Debian packages nightbench needs at run time, when apt-get exists and they are missing:
#   libusb-1.0-0      open3d's shared library links against it (import fails without it)
#   chromium(-driver) headless browser used by the report screenshot test (optional: the test skips without it)
set -u
have_lib() { ldconfig -p 2>/dev/null | grep -q "$1"; }
missing=()
have_lib libusb-1.0.so.0 || missing+=(libusb-1.0-0)
if [ "${NIGHTBENCH_SKIP_BROWSER:-0}" != "1" ] && ! command -v chromium >/dev/null 2>&1; then
  missing+=(chromium chromium-driver)
fi
[ ${#missing[@]} -eq 0 ] && exit 0
if ! command -v apt-get >/dev/null 2>&1; then
  echo "note: apt-get not found; please install: ${missing[*]}" >&2
  exit 0
fi
SUDO=""
[ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null 2>&1 && SUDO="sudo"
echo "installing system packages: ${missing[*]}"
$SUDO apt-get update -qq >/dev/null 2>&1 || true
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null \
  || echo "note: could not install ${missing[*]} (tests that need them will skip or fail with the reason)" >&2
exit 0
