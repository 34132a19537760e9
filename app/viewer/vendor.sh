#!/bin/sh
# Re-vendor three.js from the npm registry (run from anywhere; needs node/npm).
set -eu
VERSION="${1:-0.187.0}"
HERE="$(cd "$(dirname "$0")" && pwd)"
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
(cd "$TMP" && npm install --silent --no-audit --no-fund "three@$VERSION")
T="$TMP/node_modules/three"
D="$HERE/vendor/three"
mkdir -p "$D/addons/controls" "$D/addons/loaders" "$D/addons/utils"
cp "$T/build/three.module.js" "$T/build/three.core.js" "$T/LICENSE" "$D/"
cp "$T/examples/jsm/controls/OrbitControls.js" "$D/addons/controls/"
cp "$T/examples/jsm/loaders/GLTFLoader.js" "$D/addons/loaders/"
cp "$T/examples/jsm/utils/BufferGeometryUtils.js" "$T/examples/jsm/utils/SkeletonUtils.js" "$D/addons/utils/"
sed -i "1s/.*/three $VERSION from the npm registry (MIT, see LICENSE), unmodified:/" "$D/VERSION"

# Swagger UI for /docs (served from the package, so the docs work offline)
SW_VERSION="${SWAGGER_UI_VERSION:-5.35.0}"
(cd "$TMP" && npm install --silent --no-audit --no-fund "swagger-ui-dist@$SW_VERSION")
S="$TMP/node_modules/swagger-ui-dist"
D="$HERE/vendor/swagger-ui"
mkdir -p "$D"
cp "$S/swagger-ui-bundle.js" "$S/swagger-ui.css" "$S/LICENSE" "$S/favicon-32x32.png" "$D/"
echo "swagger-ui-dist $SW_VERSION from the npm registry (Apache-2.0, see LICENSE), unmodified: swagger-ui-bundle.js, swagger-ui.css, favicon-32x32.png" > "$D/VERSION"

# three-mesh-bvh: the brush's ray and sphere queries (BVH instead of a scan of every face)
BVH_VERSION="${BVH_VERSION:-0.9.18}"
(cd "$TMP" && npm install --silent --no-audit --no-fund "three-mesh-bvh@$BVH_VERSION")
B="$TMP/node_modules/three-mesh-bvh"
D="$HERE/vendor/three-mesh-bvh"
mkdir -p "$D"
cp "$B/build/index.module.js" "$B/LICENSE" "$D/"
echo "three-mesh-bvh $BVH_VERSION from the npm registry (MIT, see LICENSE), unmodified: build/index.module.js" > "$D/VERSION"
