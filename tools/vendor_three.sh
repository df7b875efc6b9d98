#!/usr/bin/env bash
# Rebuild src/musculax/viz/vendor/three-musculax.min.js: the parts of three.js (MIT, npm package
# "three") that the HTML export uses, with OrbitControls, bundled by esbuild into one IIFE that
# defines the global THREE (so it can be inlined in a single HTML file, with no module loading).
# Needs node and npm (registry only). Run from the repository root; commit the output.
set -euo pipefail
THREE_VERSION=0.187.0
ESBUILD_VERSION=0.28.2
out="$(pwd)/src/musculax/viz/vendor"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$work"
npm init -y >/dev/null
npm install --no-audit --no-fund --ignore-scripts "three@${THREE_VERSION}" "esbuild@${ESBUILD_VERSION}" >/dev/null
cat > entry.js <<'JS'
export {
  AmbientLight, BufferAttribute, BufferGeometry, Color, DirectionalLight, DoubleSide, DynamicDrawUsage, Group,
  InstancedMesh, Matrix4, Mesh, MeshLambertMaterial, OrthographicCamera, PerspectiveCamera, Quaternion, Scene,
  SphereGeometry, Vector3, WebGLRenderer, SRGBColorSpace, Box3, Sphere,
} from 'three';
export { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
JS
./node_modules/.bin/esbuild entry.js --bundle --minify --format=iife --global-name=THREE --legal-comments=none \
  --target=es2020 --outfile=bundle.js
{ printf '/* three.js %s (https://threejs.org), MIT licence: see THREE-LICENSE beside this file. */\n' "${THREE_VERSION}"
  cat bundle.js; } > "$out/three-musculax.min.js"
cp node_modules/three/LICENSE "$out/THREE-LICENSE"
sha256sum "$out/three-musculax.min.js"
