#!/usr/bin/env bash
# Makes the small GeoTIFF/world-file fixtures in tests/fixtures/geotiff/ with GDAL's
# command-line tools, and the PROJ reference points used by tests/geo_crs.rs.
# Run once (needs gdal-bin, proj-bin and python3); the outputs are committed, so the
# tests never need GDAL or PROJ.
#
#   apt-get install -y gdal-bin proj-bin && tools/make_geotiff_fixtures.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-tests/fixtures/geotiff}
mkdir -p "$OUT"
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
export GDAL_PAM_ENABLED=NO  # no .aux.xml side files

# --- The source picture: 70×50 RGB, smooth ramps (kind to JPEG) and a black
# rectangle (cols 5..15, rows 5..10) that the nodata and alpha fixtures mask out.
# 70×50 is not a multiple of the 16 px tiles, so edge tiles are padded.
python3 - "$TMP/source.ppm" <<'PY'
import math, sys
w, h = 70, 50
px = bytearray()
for y in range(h):
    for x in range(w):
        if 5 <= x < 15 and 5 <= y < 10:
            px += bytes((0, 0, 0))
        else:
            r = 30 + 3 * x
            g = 40 + 4 * y
            b = int(round(128 + 60 * math.sin(x / 5.0) * math.cos(y / 7.0)))
            px += bytes((r, g, b))
open(sys.argv[1], "wb").write(b"P6\n%d %d\n255\n" % (w, h) + bytes(px))
PY
# Reference pixels for the tests (PNG, lossless).
gdal_translate -q -of PNG "$TMP/source.ppm" "$OUT/source.png"

# UTM 34N near Kraków, 0.5 m pixels: top-left corner (430000, 5546000).
UTM=(-a_srs EPSG:32634 -a_ullr 430000 5546000 430035 5545975)
gdal_translate -q "${UTM[@]}" -of GTiff "$TMP/source.ppm" "$TMP/base.tif"

t() { # name, then creation options and other gdal_translate arguments
  local name=$1; shift
  gdal_translate -q -of GTiff "$@" "$TMP/base.tif" "$OUT/$name.tif"
}
t strip_none        -co COMPRESS=NONE
t strip_deflate     -co COMPRESS=DEFLATE -co PREDICTOR=2 -co BLOCKYSIZE=16
t strip_lzw         -co COMPRESS=LZW -co BLOCKYSIZE=7
t strip_packbits    -co COMPRESS=PACKBITS
t strip_zstd        -co COMPRESS=ZSTD
t strip_planar_deflate -co COMPRESS=DEFLATE -co INTERLEAVE=BAND -co BLOCKYSIZE=16
t tiled_none        -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16
t tiled_deflate     -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=DEFLATE
t tiled_lzw_pred    -co TILED=YES -co BLOCKXSIZE=32 -co BLOCKYSIZE=16 -co COMPRESS=LZW -co PREDICTOR=2
t tiled_zstd        -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=ZSTD
t tiled_planar_lzw  -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=LZW -co INTERLEAVE=BAND
t strip_lzma        -co COMPRESS=LZMA
t tiled_lzma_pred   -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=LZMA -co PREDICTOR=2
t tiled_webp_lossless -co TILED=YES -co BLOCKXSIZE=32 -co BLOCKYSIZE=32 -co COMPRESS=WEBP -co WEBP_LOSSLESS=TRUE
t tiled_planar_zstd -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=ZSTD -co INTERLEAVE=BAND -co PREDICTOR=2
t bigtiff_tiled_deflate -co BIGTIFF=YES -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=DEFLATE
t bigtiff_strip_none    -co BIGTIFF=YES
t bigendian_tiled_lzw   -co ENDIANNESS=BIG -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=LZW
t jpeg_ycbcr_tiled  -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=JPEG -co PHOTOMETRIC=YCBCR -co JPEG_QUALITY=90
t jpeg_ycbcr_strip  -co COMPRESS=JPEG -co PHOTOMETRIC=YCBCR -co BLOCKYSIZE=16 -co JPEG_QUALITY=90
t jpeg_rgb_tiled    -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=JPEG -co PHOTOMETRIC=RGB -co JPEG_QUALITY=90
t bigtiff_jpeg_ycbcr -co BIGTIFF=YES -co TILED=YES -co BLOCKXSIZE=32 -co BLOCKYSIZE=32 -co COMPRESS=JPEG -co PHOTOMETRIC=YCBCR -co JPEG_QUALITY=90
# How GDAL (libjpeg) itself decodes the JPEG fixtures, for a tight comparison.
for f in jpeg_ycbcr_tiled jpeg_ycbcr_strip jpeg_rgb_tiled bigtiff_jpeg_ycbcr; do
  gdal_translate -q -of PNG "$OUT/$f.tif" "$OUT/$f.gdal.png"
done
# 16-bit: each 8-bit value v becomes v·257, so scaling back by 255/65535 is exact.
t rgb16_deflate     -ot UInt16 -scale 0 255 0 65535 -co COMPRESS=DEFLATE -co PREDICTOR=2
t rgb16_bigendian_planar_tiled -ot UInt16 -scale 0 255 0 65535 -co ENDIANNESS=BIG -co INTERLEAVE=BAND -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=LZW -co PREDICTOR=2
# Grey: band 1 (red) alone.
t grey8_lzw         -b 1 -co COMPRESS=LZW
t grey16_tiled_zstd -b 1 -ot UInt16 -scale 0 255 0 65535 -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=ZSTD
# RGBA: alpha is band 1 again, so it is 0 exactly in the black rectangle.
t rgba_deflate      -b 1 -b 2 -b 3 -b 1 -co ALPHA=YES -co COMPRESS=DEFLATE
t rgba_tiled_planar -b 1 -b 2 -b 3 -b 1 -co ALPHA=YES -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co INTERLEAVE=BAND -co COMPRESS=DEFLATE
# JPEG YCbCr with GDAL's internal 1-bit mask (from the alpha band): the usual
# orthophoto layout, where nodata cannot survive lossy compression.
gdal_translate -q --config GDAL_TIFF_INTERNAL_MASK YES -of GTiff -b 1 -b 2 -b 3 -mask 4 \
  -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=JPEG -co PHOTOMETRIC=YCBCR \
  -co JPEG_QUALITY=90 "$OUT/rgba_deflate.tif" "$OUT/jpeg_ycbcr_internal_mask.tif"
gdal_translate -q --config GDAL_TIFF_INTERNAL_MASK YES -of GTiff -b 1 -b 2 -b 3 -mask 4 \
  -co COMPRESS=DEFLATE -co BLOCKYSIZE=16 "$OUT/rgba_deflate.tif" "$OUT/strip_internal_mask.tif"
# Nodata 0: the black rectangle is nodata.
t nodata_deflate    -a_nodata 0 -co COMPRESS=DEFLATE
# Georeferencing variants.
t pixel_is_point    -mo AREA_OR_POINT=Point
t epsg2180   -a_srs EPSG:2180  -a_ullr 566000 244000 566035 243975
t epsg3035   -a_srs EPSG:3035  -a_ullr 5000000 3000000 5000035 2999975
t epsg4326   -a_srs EPSG:4326  -a_ullr 22.46 60.404 22.4607 60.4035
t epsg32734  -a_srs EPSG:32734 -a_ullr 260000 6240000 260035 6239975
# A rotated geotransform is written as ModelTransformation.
cat > "$TMP/rotated.vrt" <<VRT
<VRTDataset rasterXSize="70" rasterYSize="50">
  <SRS>EPSG:32634</SRS>
  <GeoTransform>430000, 0.5, 0.1, 5546000, 0.05, -0.5</GeoTransform>
  <VRTRasterBand dataType="Byte" band="1"><SimpleSource><SourceFilename relativeToVRT="0">$TMP/base.tif</SourceFilename><SourceBand>1</SourceBand></SimpleSource></VRTRasterBand>
  <VRTRasterBand dataType="Byte" band="2"><SimpleSource><SourceFilename relativeToVRT="0">$TMP/base.tif</SourceFilename><SourceBand>2</SourceBand></SimpleSource></VRTRasterBand>
  <VRTRasterBand dataType="Byte" band="3"><SimpleSource><SourceFilename relativeToVRT="0">$TMP/base.tif</SourceFilename><SourceBand>3</SourceBand></SimpleSource></VRTRasterBand>
</VRTDataset>
VRT
gdal_translate -q -of GTiff "$TMP/rotated.vrt" "$OUT/model_transformation.tif"
# A palette image: band 1 through a 256-entry grey-to-colour table.
python3 - "$TMP/palette.vrt" "$TMP/base.tif" <<'PY'
import sys
entries = "".join('<Entry c1="%d" c2="%d" c3="%d" c4="255"/>' % (i, 255 - i, (i * 7) % 256) for i in range(256))
open(sys.argv[1], "w").write(
    '<VRTDataset rasterXSize="70" rasterYSize="50"><SRS>EPSG:32634</SRS>'
    '<GeoTransform>430000, 0.5, 0, 5546000, 0, -0.5</GeoTransform>'
    '<VRTRasterBand dataType="Byte" band="1"><ColorInterp>Palette</ColorInterp><ColorTable>%s</ColorTable>'
    '<SimpleSource><SourceFilename relativeToVRT="0">%s</SourceFilename><SourceBand>1</SourceBand></SimpleSource>'
    '</VRTRasterBand></VRTDataset>' % (entries, sys.argv[2]))
PY
gdal_translate -q -of GTiff -co COMPRESS=DEFLATE "$TMP/palette.vrt" "$OUT/palette_deflate.tif"

# --- Layouts where a plain TIFF reading differs from GDAL's.
# An external mask (.msk beside the file, 8-bit, 0 = masked) from the alpha band.
gdal_translate -q --config GDAL_TIFF_INTERNAL_MASK NO -of GTiff -b 1 -b 2 -b 3 -mask 4 \
  -co COMPRESS=DEFLATE "$OUT/rgba_deflate.tif" "$OUT/external_mask.tif"
# SPARSE_OK: the all-zero blocks (the top-left 32×16 px) are never written; GDAL
# reads them as 0 (no nodata is set), so they are black data, not holes.
python3 - "$TMP/zero.raw" "$TMP/zero.hdr" <<'PY2'
import math, sys
w, h = 70, 50
bands = [bytearray(w * h) for _ in range(3)]
for y in range(h):
    for x in range(w):
        v = (30 + 3 * x, 40 + 4 * y, int(round(128 + 60 * math.sin(x / 5.0) * math.cos(y / 7.0))))
        if x < 32 and y < 16:
            v = (0, 0, 0)
        for k in range(3):
            bands[k][y * w + x] = v[k]
open(sys.argv[1], "wb").write(bytes(bands[0] + bands[1] + bands[2]))
open(sys.argv[2], "w").write("ENVI\nsamples = 70\nlines = 50\nbands = 3\nheader offset = 0\n"
                             "file type = ENVI Standard\ndata type = 1\ninterleave = bsq\nbyte order = 0\n")
PY2
gdal_translate -q "${UTM[@]}" -of GTiff -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 \
  -co SPARSE_OK=TRUE -co COMPRESS=DEFLATE "$TMP/zero.raw" "$OUT/sparse_tiled.tif"
gdal_translate -q -of PNG "$OUT/sparse_tiled.tif" "$OUT/sparse_tiled.gdal.png"
# A palette whose ColorMap holds 0–255 values (some writers store 8-bit tables):
# palette_deflate with every ColorMap entry divided by 257. GDAL detects such tables.
python3 - "$OUT/palette_deflate.tif" "$OUT/palette_8bit_colormap.tif" <<'PY2'
import struct, sys
d = bytearray(open(sys.argv[1], "rb").read())
assert d[:4] == b"II*\0"
ifd = struct.unpack_from("<I", d, 4)[0]
for i in range(struct.unpack_from("<H", d, ifd)[0]):
    tag, typ, count, at = struct.unpack_from("<HHII", d, ifd + 2 + 12 * i)
    if tag == 320:
        values = struct.unpack_from("<%dH" % count, d, at)
        struct.pack_into("<%dH" % count, d, at, *[v // 257 for v in values])
open(sys.argv[2], "wb").write(d)
PY2
# Three bands written PHOTOMETRIC=MINISBLACK: GDAL's metadata (tag 42112) says they
# are red, green and blue.
t minisblack_rgb -co PHOTOMETRIC=MINISBLACK -co COMPRESS=DEFLATE
# RGBA through JPEG (four components, no colour transform), and GDAL's decoding of it.
gdal_translate -q -of GTiff -co TILED=YES -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=JPEG \
  -co JPEG_QUALITY=90 -co ALPHA=YES "$OUT/rgba_deflate.tif" "$OUT/rgba_jpeg_tiled.tif"
gdal_translate -q -of PNG "$OUT/rgba_jpeg_tiled.tif" "$OUT/rgba_jpeg_tiled.gdal.png"
rm -f "$OUT"/*.aux.xml

# --- World files: rasters without GeoTIFF tags plus a sidecar (CRS given by the caller).
gdal_translate -q -of GTiff -co PROFILE=BASELINE -co TFW=YES "$TMP/base.tif" "$OUT/worldfile_plain.tif"
# GDAL writes .wld for both; rename to the usual .pgw/.jgw.
gdal_translate -q -of PNG -co WORLDFILE=YES "$TMP/base.tif" "$OUT/worldfile.png"
mv "$OUT/worldfile.wld" "$OUT/worldfile.pgw"
gdal_translate -q -of JPEG -co WORLDFILE=YES -co QUALITY=90 "$TMP/base.tif" "$OUT/worldfile.jpg"
mv "$OUT/worldfile.wld" "$OUT/worldfile.jgw"
# An RGBA PNG (alpha = red) with a .wld sidecar.
gdal_translate -q -of PNG -b 1 -b 2 -b 3 -b 1 -co WORLDFILE=YES "$TMP/base.tif" "$TMP/rgba.png"
cp "$TMP/rgba.png" "$OUT/worldfile_rgba.png"
cp "$TMP/rgba.wld" "$OUT/worldfile_rgba.wld" 2>/dev/null || cp "$TMP/rgba.pgw" "$OUT/worldfile_rgba.wld"
rm -f "$OUT"/*.aux.xml

# --- Malformed and unsupported files.
gdal_translate -q -of GTiff -co PROFILE=BASELINE "$TMP/base.tif" "$OUT/no_georef.tif"
head -c 2000 "$OUT/tiled_deflate.tif" > "$OUT/truncated.tif"
head -c 6 "$OUT/strip_none.tif" > "$OUT/truncated_header.tif"
printf 'this is not an image\n' > "$OUT/not_an_image.tif"
gdal_translate -q -of GTiff -ot Float32 -co COMPRESS=DEFLATE "$TMP/base.tif" "$OUT/unsupported_float32.tif"
gdal_translate -q -of GTiff -co NBITS=1 -b 1 "$TMP/base.tif" "$OUT/unsupported_1bit.tif"
gdal_translate -q -of GTiff -co PHOTOMETRIC=CMYK -b 1 -b 2 -b 3 -b 1 "$TMP/base.tif" "$OUT/unsupported_cmyk.tif"
gdal_translate -q -of GTiff -a_srs "+proj=tmerc +lat_0=0 +lon_0=17.3 +k=1 +x_0=0 +y_0=0 +ellps=GRS80 +units=m" "$TMP/base.tif" "$OUT/unsupported_user_crs.tif"
gdal_translate -q -of GTiff -a_srs EPSG:27700 "$TMP/base.tif" "$OUT/unsupported_epsg27700.tif"
gdal_translate -q -of GTiff -a_srs EPSG:32634 -gcp 0 0 430000 5546000 -gcp 70 0 430035 5546000 -gcp 0 50 430000 5545975 "$TMP/source.ppm" "$OUT/unsupported_gcps.tif"
# Bad tags: strip offsets pointing past the end of the file; a zero image width.
python3 - "$OUT/strip_none.tif" "$OUT" <<'PY'
import struct, sys
src, out = sys.argv[1], sys.argv[2]
data = bytearray(open(src, "rb").read())
assert data[:4] == b"II*\0"
ifd = struct.unpack_from("<I", data, 4)[0]
n = struct.unpack_from("<H", data, ifd)[0]
def patched(tag_wanted, value):
    d = bytearray(data)
    for i in range(n):
        e = ifd + 2 + 12 * i
        tag, typ, count = struct.unpack_from("<HHI", d, e)
        if tag == tag_wanted:
            if typ == 3:
                struct.pack_into("<H", d, e + 8, value)
            else:
                struct.pack_into("<I", d, e + 8, value)
            return d
    raise SystemExit("tag %d not found" % tag_wanted)
# StripOffsets (273): with several strips the entry holds the offset of the array;
# point the array itself past the end of the file.
open(out + "/bad_strip_offsets.tif", "wb").write(patched(273, len(data) + 1000))
open(out + "/bad_zero_width.tif", "wb").write(patched(256, 0))
PY
rm -f "$OUT"/*.aux.xml

# --- PROJ reference points: "epsg lat lon x y" (x = easting or longitude).
ref="$OUT/proj_reference.txt"
gen() { # epsg lat_min lat_max lon_min lon_max count seed axis_swap
  awk -v a="$2" -v b="$3" -v c="$4" -v d="$5" -v n="$6" -v s="$7" \
    'BEGIN{srand(s); for(i=0;i<n;i++){printf "%.9f %.9f\n", a+(b-a)*rand(), c+(d-c)*rand()}}' > "$TMP/pts.txt"
  # cs2cs uses each EPSG code's own axis order (2180, 3035, 4258: northing/latitude
  # first); the swap flag puts easting/longitude first.
  cs2cs -d 10 EPSG:4326 "EPSG:$1" < "$TMP/pts.txt" | paste "$TMP/pts.txt" - |
    awk -v e="$1" -v sw="$8" '{ if (sw=="1") {x=$4; y=$3} else {x=$3; y=$4}; printf "%s %s %s %s %s\n", e, $1, $2, x, y }'
}
{
  echo "# epsg lat lon x y  (x = easting or longitude, y = northing or latitude); PROJ $(cs2cs 2>&1 | head -1)"
  gen 4258 -80 80 -180 180 10 11 1
  gen 3857 -85 85 -180 180 20 12 0
  gen 2180 49 55 14 24.5 20 13 1
  gen 3035 35 70 -10 40 20 14 1
  for z in $(seq 1 60); do
    cm=$(( z * 6 - 183 ))
    gen $((32600 + z)) 0 84 $((cm - 3)) $((cm + 3)) 3 $((100 + z)) 0
    gen $((32700 + z)) -80 0 $((cm - 3)) $((cm + 3)) 3 $((200 + z)) 0
  done
  for z in $(seq 28 38); do
    cm=$(( z * 6 - 183 ))
    gen $((25800 + z)) 35 72 $((cm - 3)) $((cm + 3)) 3 $((300 + z)) 0
  done
} > "$ref"
ls -l "$OUT"
