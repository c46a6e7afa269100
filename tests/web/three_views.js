// Six 90-degree views of a three.js scene from the origin, along +X, -X, +Y, -Y, +Z, -Z, rendered
// into an RGBA32F target with no tone mapping and read back (tests/test_three.py's pages).
import * as THREE from "three";
import { f32ToBase64 } from "./common.js";

export function linearRenderer(size) {
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setSize(size, size);
  renderer.toneMapping = THREE.NoToneMapping;
  return renderer;
}

// read(camera) -> { matrixWorld, pixels }: one frame of `scene` through `camera`, rows bottom first.
export function frameReader(renderer, scene, size) {
  const target = new THREE.WebGLRenderTarget(size, size, { type: THREE.FloatType, format: THREE.RGBAFormat });
  target.texture.colorSpace = THREE.LinearSRGBColorSpace;
  return (camera) => {
    camera.updateMatrixWorld();
    renderer.setRenderTarget(target);
    renderer.render(scene, camera);
    const pixels = new Float32Array(size * size * 4);
    renderer.readRenderTargetPixels(target, 0, 0, size, size, pixels);  // row 0 = bottom
    return { matrixWorld: Array.from(camera.matrixWorld.elements), pixels: f32ToBase64(pixels) };  // a copy: three reuses the array
  };
}

export function axisViews(read) {
  const camera = new THREE.PerspectiveCamera(90, 1, 0.1, 10);
  const views = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]];
  return views.map((look) => {
    camera.up.set(0, look[1] ? 0 : 1, look[1] ? -look[1] : 0);  // any up not along the view
    camera.position.set(0, 0, 0);
    camera.lookAt(...look);
    return { look, ...read(camera) };
  });
}

// A mirror sphere (radius 1, metal, roughness 0) lit by `cube` as scene.environment (three prefilters
// it, PMREMGenerator) in front of a black background, seen from (0, 0, 3) down -Z with a vertical
// field of `fov` degrees.
export function mirrorSphereView(scene, cube, read, fov) {
  scene.background = null;
  scene.environment = cube;
  const mirror = new THREE.MeshStandardMaterial({ color: 0xffffff, metalness: 1, roughness: 0 });
  scene.add(new THREE.Mesh(new THREE.SphereGeometry(1, 64, 32), mirror));
  const camera = new THREE.PerspectiveCamera(fov, 1, 0.1, 10);
  camera.position.set(0, 0, 3);
  camera.lookAt(0, 0, 0);
  return read(camera);
}
