#!/usr/bin/env bash
# Optional system packages: CuraEngine (external slicer backend) and its settings file.
# Installs them when we are root with apt; otherwise says what is missing and carries on,
# because the built-in slicer needs nothing outside Python.
set -u
if command -v CuraEngine >/dev/null 2>&1; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null 2>&1; then
  echo "note: CuraEngine not found; install Debian's 'cura-engine' to use slicer.backend = \"cura\"" >&2
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq >/dev/null 2>&1 || true
apt-get install -y -qq cura-engine >/dev/null 2>&1 \
  || echo "note: could not install cura-engine; the cura backend stays unavailable" >&2
exit 0
