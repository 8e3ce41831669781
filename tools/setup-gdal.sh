#!/usr/bin/env bash
# GDAL's command-line tools (Debian's gdal-bin), the reference the GeoTIFF
# reader's differential test compares with (crates/embedmatch-core/tests/it/
# geo_gdal_differential.rs; ignored without them). Needs root and apt-get.
set -euo pipefail
if command -v gdal_translate >/dev/null 2>&1; then
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "setup-gdal: no apt-get here; install GDAL's tools (gdal-bin) by hand" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends gdal-bin >/dev/null
gdal_translate --version
