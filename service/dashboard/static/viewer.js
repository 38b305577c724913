// The offline 3-D view: loads a GLB (object + hand at the pre-grasp and the final simulated configuration, written
// by sim.visual) with the vendored three.js, rotatable with OrbitControls. Scene units are metres, +Z up (world frame).
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

const el = document.getElementById("viewer");
const note = document.getElementById("viewer-note");

function say(text) { if (note) note.textContent = text; }

function groupOf(obj) {
  const name = (obj.userData && obj.userData.name) || obj.name || "";
  if (name.startsWith("pregrasp__")) return "pregrasp";
  if (name.startsWith("final__")) return "final";
  if (name === "table") return "table";
  if (name === "object") return "object";
  return null;
}

function main() {
  if (!el) return;
  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  } catch (err) {
    el.dataset.error = "webgl";
    say("This browser cannot create a WebGL context, so the 3-D view is unavailable (the thumbnails still show each grasp).");
    return;
  }
  const width = el.clientWidth || 480, height = el.clientHeight || 400;
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setSize(width, height);
  el.appendChild(renderer.domElement);

  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xffffff);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x777777, 2.0));
  const sun = new THREE.DirectionalLight(0xffffff, 1.5);
  sun.position.set(0.5, -0.6, 1.0);
  scene.add(sun);
  const camera = new THREE.PerspectiveCamera(40, width / height, 0.001, 100);
  camera.up.set(0, 0, 1);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.enableDamping = true;
  let current = null;
  let frames = 0;

  function render() {
    controls.update();
    renderer.render(scene, camera);
    frames += 1;
    if (frames === 2 && current) { el.dataset.rendered = "1"; }
    requestAnimationFrame(render);
  }

  function applyToggles() {
    if (!current) return;
    document.querySelectorAll(".viewer-controls input[data-group]").forEach((box) => {
      current.traverse((o) => { if (groupOf(o) === box.dataset.group) o.visible = box.checked; });
    });
  }

  function load(url, title) {
    el.dataset.rendered = "0";
    say("loading " + url + " …");
    new GLTFLoader().load(url, (gltf) => {
      if (current) { scene.remove(current); }
      current = gltf.scene;
      scene.add(current);
      let meshes = 0;
      current.traverse((o) => { if (o.isMesh) meshes += 1; });
      const box = new THREE.Box3().setFromObject(current);
      const size = box.getSize(new THREE.Vector3()).length() || 0.2;
      const centre = box.getCenter(new THREE.Vector3());
      controls.target.copy(centre);
      camera.position.set(centre.x + 0.9 * size, centre.y - 1.1 * size, centre.z + 0.7 * size);
      camera.near = size / 100; camera.far = size * 100; camera.updateProjectionMatrix();
      applyToggles();
      el.dataset.meshes = String(meshes);
      frames = 0;
      const t = document.getElementById("viewer-title");
      if (t && title) t.textContent = title;
      say(meshes + " meshes loaded");
    }, undefined, (err) => {
      el.dataset.error = "load";
      say("Could not load the 3-D view (" + (err && err.message ? err.message : err) + ").");
    });
  }

  document.querySelectorAll(".viewer-controls input[data-group]").forEach((box) => box.addEventListener("change", applyToggles));
  document.querySelectorAll("a.show3d").forEach((a) => a.addEventListener("click", (ev) => {
    ev.preventDefault();
    load(a.dataset.glb, "rank " + a.dataset.rank);
  }));
  window.addEventListener("resize", () => {
    const w = el.clientWidth || width, h = el.clientHeight || height;
    renderer.setSize(w, h); camera.aspect = w / h; camera.updateProjectionMatrix();
  });
  load(el.dataset.glb, null);
  render();
}

main();
