#!/usr/bin/env bash
# Optional system packages for the external slicer backends:
#   * CuraEngine (Debian 'cura-engine'), installed with apt-get when we are root;
#   * its settings files fdmprinter.def.json + fdmextruder.def.json, which ship in Debian's 'cura'
#     package: fetched with 'apt-get download cura' and unpacked with 'dpkg -x' (the Cura GUI is
#     not installed) into /opt/aerial-print/cura-definitions (root) or .venv/share/cura-definitions.
# groundstation/slicing/cura_backend.py looks in both places. Anything that cannot be installed is
# reported and skipped: the built-in slicer needs nothing outside Python.
# PrusaSlicer ('prusa-slicer', ~420 MiB) is not installed here; install it by hand to use it.
set -u
cd "$(dirname "$0")/.."

note() { echo "note: $*" >&2; }

if [ "$(id -u)" -eq 0 ]; then
  DEFS_DIR="${AERIAL_PRINT_CURA_DEFINITIONS:-/opt/aerial-print/cura-definitions}"
else
  DEFS_DIR="${AERIAL_PRINT_CURA_DEFINITIONS:-$PWD/.venv/share/cura-definitions}"
fi

have_apt=0
command -v apt-get >/dev/null 2>&1 && have_apt=1
updated=0
apt_update() {
  if [ "$updated" -eq 0 ] && [ "$(id -u)" -eq 0 ]; then
    apt-get update -qq >/dev/null 2>&1 || true
    updated=1
  fi
}

# 1. CuraEngine itself.
if ! command -v CuraEngine >/dev/null 2>&1; then
  if [ "$(id -u)" -eq 0 ] && [ "$have_apt" -eq 1 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt_update
    apt-get install -y -qq cura-engine >/dev/null 2>&1 \
      || note "could not install cura-engine; the cura backend stays unavailable"
  else
    note "CuraEngine not found; install Debian's 'cura-engine' to use slicer.backend = \"cura\""
  fi
fi

# 2. Its settings definitions, from the 'cura' package, without installing the GUI.
if [ -f "$DEFS_DIR/fdmprinter.def.json" ] && [ -f "$DEFS_DIR/fdmextruder.def.json" ]; then
  exit 0
fi
if [ -f /usr/share/cura/resources/definitions/fdmprinter.def.json ]; then
  mkdir -p "$DEFS_DIR" && cp /usr/share/cura/resources/definitions/fdm*.def.json "$DEFS_DIR"/ \
    && exit 0
fi
if [ "$have_apt" -eq 0 ] || ! command -v dpkg >/dev/null 2>&1; then
  note "no apt-get/dpkg: fetch fdmprinter.def.json from Cura yourself and set" \
       "AERIAL_PRINT_CURA_DEFINITIONS to its folder"
  exit 0
fi
apt_update
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
chmod 777 "$work" 2>/dev/null || true
if (cd "$work" && apt-get download cura >/dev/null 2>&1) \
   && dpkg -x "$work"/cura_*.deb "$work/x" \
   && [ -f "$work/x/usr/share/cura/resources/definitions/fdmprinter.def.json" ]; then
  mkdir -p "$DEFS_DIR"
  cp "$work"/x/usr/share/cura/resources/definitions/fdm*.def.json "$DEFS_DIR"/
  echo "CuraEngine definitions installed in $DEFS_DIR" >&2
else
  note "could not fetch Debian's 'cura' package for fdmprinter.def.json; the cura backend" \
       "stays unavailable"
fi
exit 0
