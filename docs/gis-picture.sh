#!/usr/bin/env bash
# Draws docs/gis.png with GDAL alone (Debian's gdal-bin): a run's count-rate GeoTIFF on a log
# colour ramp, with the region's outline (red) and the robots' tracks (white) from its GeoJSON
# burnt in, 5 m of margin around the region. Usage: docs/gis-picture.sh RUN_DIR [OUT.png]
# (RUN_DIR as `swarm run --out` or `sim --out` leaves it, with gis/ inside).
set -euo pipefail
run="${1:?usage: docs/gis-picture.sh RUN_DIR [OUT.png]}"
out="${2:-docs/gis.png}"
gis="$run/gis"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
cat > "$tmp/ramp.txt" <<'RAMP'
nv 255 255 255 0
0% 68 1 84
25% 59 82 139
50% 33 145 140
75% 94 201 98
100% 253 231 37
RAMP
gdal_calc.py --quiet -A "$gis/count_rate.tif" --outfile "$tmp/log.tif" --calc "log10(A)" --NoDataValue=-9999
gdaldem color-relief -q "$tmp/log.tif" "$tmp/ramp.txt" "$tmp/rgb.tif" -alpha
# The region's bounding box in the file's projected metres, and 5 m around it.
read -r x0 y1 x1 y0 < <(gdalinfo -json "$gis/count_rate.tif" | python3 -c '
import json, sys
g = json.load(sys.stdin)
gt, (w, h) = g["geoTransform"], g["size"]
print(gt[0] - 5, gt[3] + 5, gt[0] + w * gt[1] + 5, gt[3] + h * gt[5] - 5)')
gdalwarp -q -te "$x0" "$y0" "$x1" "$y1" -ts 660 0 -r near -dstalpha "$tmp/rgb.tif" "$tmp/big.tif"
ogr2ogr -q -f GeoJSON "$tmp/lines.geojson" "$gis/mission.geojson" -dialect SQLite -sql \
  "SELECT kind, ST_Boundary(geometry) AS geometry FROM \"default\" WHERE kind = 'region'
   UNION ALL SELECT kind, geometry FROM \"default\" WHERE kind = 'track'"
gdal_rasterize -q -b 1 -b 2 -b 3 -b 4 -burn 255 -burn 255 -burn 255 -burn 255 \
  -where "kind = 'track'" "$tmp/lines.geojson" "$tmp/big.tif"
gdal_rasterize -q -b 1 -b 2 -b 3 -b 4 -burn 230 -burn 40 -burn 40 -burn 255 \
  -where "kind = 'region'" "$tmp/lines.geojson" "$tmp/big.tif"
gdal_translate -q -of PNG "$tmp/big.tif" "$out"
echo "wrote $out"
