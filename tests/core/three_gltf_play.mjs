// Run by node: load a glTF with three.js's GLTFLoader, play its first clip with an AnimationMixer and
// print, per time (s), how many meshes are shown (non-zero world scale) and the shown one's CPU-morphed
// world positions, as JSON. Usage: node three_gltf_play.mjs <three install dir> <file.glb> <time> ...
import fs from "fs";
import path from "path";
import { pathToFileURL } from "url";
const threeDir = process.argv[2];
const THREE = await import(pathToFileURL(path.join(threeDir, "node_modules/three/build/three.module.js")));
const { GLTFLoader } = await import(pathToFileURL(path.join(threeDir, "node_modules/three/examples/jsm/loaders/GLTFLoader.js")));
const file = process.argv[3];
const times = process.argv.slice(4).map(Number);
const bytes = fs.readFileSync(file);
const buffer = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
new GLTFLoader().parse(buffer, "", (gltf) => {
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const clip = gltf.animations[0];
  mixer.clipAction(clip).play();
  const meshes = [];
  gltf.scene.traverse((o) => { if (o.isMesh) meshes.push(o); });
  const out = [];
  for (const t of times) {
    mixer.setTime(t);
    gltf.scene.updateMatrixWorld(true);
    const shown = meshes.filter((m) => new THREE.Vector3().setFromMatrixScale(m.matrixWorld).x > 1e-9);
    let positions = [];
    if (shown.length) {
      const m = shown[0];
      const base = m.geometry.attributes.position;
      const targets = m.geometry.morphAttributes.position;
      const w = m.morphTargetInfluences;
      const v = new THREE.Vector3();
      for (let i = 0; i < base.count; i++) {
        v.fromBufferAttribute(base, i);
        targets.forEach((target, k) => { v.x += w[k] * target.getX(i); v.y += w[k] * target.getY(i); v.z += w[k] * target.getZ(i); });
        v.applyMatrix4(m.matrixWorld);
        positions.push([v.x, v.y, v.z]);
      }
    }
    out.push({ time: t, shown: shown.length, positions });
  }
  console.log("PLAYED " + JSON.stringify({ duration: clip.duration, frames: out }));
}, (error) => { console.error(String(error)); process.exit(2); });
