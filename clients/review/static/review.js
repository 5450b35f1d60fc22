// The rigless review page: the version list, two synced three.js viewers of the jobs' glTF clips
// (morph-target chunks switched by STEP scale tracks, see engine/core/export/gltf.py), media and notes.
// Everything comes from this page's own server (/api/..., /vendor/three/...): no request leaves the machine.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const token = new URLSearchParams(location.search).get("token") || "";
const $ = (sel, root = document) => root.querySelector(sel);

async function api(path, body) {
  const options = { headers: { "X-Rigless-Token": token } };
  if (body !== undefined) {
    options.method = "POST";
    options.headers["Content-Type"] = "application/json";
    options.body = JSON.stringify(body);
  }
  const reply = await fetch(`/api/${path}`, options);
  if (!reply.ok) throw await replyError(reply);
  return reply.json();
}

// The engine's coded error of a failed reply (its JSON body), else the HTTP status.
async function replyError(reply) {
  let error = { code: String(reply.status), message: reply.statusText };
  try { error = (await reply.json()).error; } catch (_) { /* not JSON */ }
  return Object.assign(new Error(`${error.code}: ${error.message}`), error);
}

// A clip's glTF bytes: the download the page's head started for the newest one, else a new one.
async function fetchClip(job) {
  const early = window.early?.clips[job];
  if (early) delete window.early.clips[job];
  const reply = await (early || fetch(`/api/clip/${job}.glb?token=${token}`));
  if (!reply.ok) throw await replyError(reply);
  return reply.arrayBuffer();
}

// One material for every clip: Lambert shading compiles far faster than PBR on a software GL.
const material = new THREE.MeshLambertMaterial({ color: 0xd8d4cc, side: THREE.DoubleSide });

const fmt = {
  pct: (x) => (x == null ? "–" : `${(100 * x).toFixed(1)} %`),
  deg: (x) => (x == null ? "–" : `${x.toFixed(1)}°`),
  len: (x) => (x == null ? "–" : x.toPrecision(2)),
};

function warnings(figures) {
  const list = figures.warnings || (figures.warning ? [figures.warning] : []);
  return list.length ? list.join("; ") : "";
}

// -- one viewer ------------------------------------------------------------------------------

class Viewer {
  constructor(slot, article) {
    this.slot = slot;
    this.el = article;
    this.frames = 0;
    this.fps = 24;
    this.frame = 0;
    this.playing = false;
    this.listeners = [];
    this.renderer = null; // a WebGL context is made for the first clip shown, not before
    this.scene = new THREE.Scene();
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x556070, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 2.2);
    sun.position.set(2, 4, 3);
    this.scene.add(sun);
    this.camera = new THREE.PerspectiveCamera(35, 4 / 3, 0.01, 1000);
    $(".play", article).onclick = () => (this.playing ? this.pause() : this.play());
    $(".first", article).onclick = () => this.setFrame(0);
    $(".last", article).onclick = () => this.setFrame(this.frames - 1);
    $(".prev", article).onclick = () => this.step(-1);
    $(".next", article).onclick = () => this.step(1);
    $(".slider", article).oninput = (e) => { this.pause(); this.setFrame(Number(e.target.value)); };
    $(".up", article).onchange = () => this.orient();
    $(".note-save", article).onclick = () => this.saveNote();
    $(".render", article).onclick = () => this.render();
    $(".slot", article).textContent = slot;
  }

  context() {
    if (this.renderer) return;
    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(1);
    this.renderer.setClearColor(0xd9dce0);
    $(".view", this.el).appendChild(this.renderer.domElement);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.addEventListener("change", () => this.draw());
    new ResizeObserver(() => this.resize()).observe($(".view", this.el));
    this.resize();
  }

  resize() {
    if (!this.renderer) return;
    const view = $(".view", this.el);
    const w = view.clientWidth, h = view.clientHeight;
    if (!w || !h) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.draw();
  }

  async load(entry) {
    this.pause();
    this.entry = entry;
    this.el.dataset.state = "loading";
    this.el.dataset.job = entry.job;
    $(".title", this.el).textContent = `${entry.job} · ${entry.kind}${entry.mesh ? " · " + entry.mesh : ""}`;
    this.showFigures(entry);
    this.showReview(entry.review);
    this.showMedia(entry);
    if (this.root) this.scene.remove(this.root);
    this.root = null;
    this.context();
    this.draw();
    let buffer;
    const mark = (what) => { page.timings[`${this.slot} ${what}`] = performance.now(); };
    try {
      buffer = await fetchClip(entry.job);
      mark("fetched");
    } catch (error) {
      this.el.dataset.state = "error";
      $(".title", this.el).textContent = `${entry.job}: ${error.message}`;
      return;
    }
    if (this.entry !== entry) return; // another version was picked meanwhile
    const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(buffer, "", resolve, reject));
    mark("parsed");
    this.root = new THREE.Group();
    this.root.add(gltf.scene);
    this.scene.add(this.root);
    this.mixer = new THREE.AnimationMixer(gltf.scene);
    const clip = gltf.animations[0];
    this.fps = entry.figures?.fps || 24;
    this.frames = entry.figures?.frames || (clip ? Math.round(clip.duration * this.fps) + 1 : 1);
    if (clip) {
      this.action = this.mixer.clipAction(clip);
      this.action.setLoop(THREE.LoopOnce, 1);
      this.action.clampWhenFinished = true;
      this.action.play();
    }
    this.chunks = [];
    gltf.scene.traverse((o) => {
      if (o.isMesh) {
        o.material = material;
        o.frustumCulled = false; // morphed vertices leave the rest pose's bounds
        this.chunks.push(o);
      }
    });
    const slider = $(".slider", this.el);
    slider.max = String(this.frames - 1);
    this.frame = 0;
    this.orient();
    mark("framed");
    this.setFrame(0);
    this.renderer.getContext().finish();
    mark("drawn");
    this.el.dataset.state = "ready";
  }

  // The camera frames the clip's first, middle and last poses (morphed vertices, from its Y or Z up).
  orient() {
    if (!this.root) return;
    this.root.rotation.set($(".up", this.el).value === "z" ? -Math.PI / 2 : 0, 0, 0);
    const box = new THREE.Box3(), shown = this.frame;
    for (const k of new Set([0, Math.floor((this.frames - 1) / 2), this.frames - 1])) {
      this.setFrame(k, false);
      this.root.updateMatrixWorld(true);
      this.root.traverse((o) => {
        if (o.isMesh && new THREE.Vector3().setFromMatrixScale(o.matrixWorld).x > 1e-9) box.expandByObject(o, true);
      });
    }
    this.setFrame(shown, false);
    const center = box.getCenter(new THREE.Vector3());
    const size = box.getSize(new THREE.Vector3()).length() || 1;
    this.camera.near = size / 100;
    this.camera.far = size * 100;
    this.camera.position.copy(center).add(new THREE.Vector3(0.9, 0.45, 1.6).normalize().multiplyScalar(size * 1.5));
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(center);
    this.controls.update();
    this.draw();
  }

  // Frame-accurate: the mixer's clip time is frame / fps (the export's key times).
  setFrame(k, notify = true) {
    if (!this.frames) return;
    this.frame = Math.min(Math.max(0, Math.round(k)), this.frames - 1);
    if (this.action) {
      this.action.enabled = true;
      this.action.paused = false;
      this.action.time = this.frame / this.fps;
      this.mixer.update(0);
    }
    // only the chunk the STEP scale tracks show is drawn (its morph targets are built on first use)
    for (const chunk of this.chunks || []) chunk.visible = chunk.scale.x !== 0;
    $(".slider", this.el).value = String(this.frame);
    $(".frame", this.el).textContent = `${this.frame + 1} / ${this.frames}`;
    this.el.dataset.frame = String(this.frame);
    if (!notify) return;
    this.draw();
    for (const listener of this.listeners) listener(this.frame);
  }

  step(delta) {
    this.pause();
    this.setFrame((this.frame + delta + this.frames) % this.frames);
  }

  // Plays at the job's fps on the page's clock, one whole frame at a time, looping.
  play() {
    if (!this.frames || this.playing) return;
    this.playing = true;
    $(".play", this.el).innerHTML = "&#x2016;";
    const start = performance.now() - (this.frame / this.fps) * 1000;
    const tick = (now) => {
      if (!this.playing) return;
      const k = Math.floor(((now - start) / 1000) * this.fps) % this.frames;
      if (k !== this.frame) this.setFrame(k);
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }

  pause() {
    this.playing = false;
    $(".play", this.el).innerHTML = "&#x25B6;";
  }

  draw() {
    if (!this.renderer) return;
    this.renderer.render(this.scene, this.camera);
    this.el.dataset.drawn = String(Number(this.el.dataset.drawn || 0) + 1);
  }

  showFigures(entry) {
    const f = entry.figures || {};
    const parts = [`${f.frames ?? "?"} frames at ${f.fps ?? "?"} fps`];
    if ("max_strain" in f) parts.push(`strain ${fmt.pct(f.max_strain)}`);
    if ("knee_flexion" in f) parts.push(`knee flexion ${fmt.deg(f.knee_flexion)}`);
    if ("max_foot_slide" in f) parts.push(`foot slide ${fmt.len(f.max_foot_slide)}`);
    if (warnings(f)) parts.push(`⚠ ${warnings(f)}`);
    if (!entry.known) parts.push("(the engine no longer has this job: its review and files remain)");
    $(".figures", this.el).textContent = parts.join(" · ");
  }

  showReview(review) {
    const list = $(".notes", this.el);
    list.replaceChildren();
    for (const note of review?.notes || []) {
      const li = document.createElement("li");
      const time = document.createElement("time");
      time.textContent = new Date(note.time * 1000).toLocaleString();
      li.append(time, note.text);
      list.append(li);
    }
    this.el.dataset.status = review?.status || "";
  }

  showMedia(entry) {
    const media = entry.media || {};
    const video = $(".mp4", this.el), sheet = $(".sheet", this.el);
    video.hidden = !media.mp4;
    sheet.hidden = !media.sheet;
    if (media.mp4) video.src = `/api/media/${entry.job}/mp4?token=${token}`;
    else video.removeAttribute("src");
    if (media.sheet) sheet.src = `/api/media/${entry.job}/sheet?token=${token}`;
    $(".render", this.el).hidden = !entry.known || entry.evicted || (media.mp4 && media.sheet);
  }

  async saveNote() {
    const text = $(".note-text", this.el).value.trim();
    const status = $(".note-status", this.el).value;
    $(".note-error", this.el).textContent = "";
    if (!this.entry || (!text && !status)) return;
    try {
      const review = await api(`note/${this.entry.job}`, { text: text || undefined, status: status || undefined });
      $(".note-text", this.el).value = "";
      $(".note-status", this.el).value = "";
      this.entry.review = { status: review.status, notes: review.notes };
      this.showReview(this.entry.review);
      page.refresh();
    } catch (error) {
      $(".note-error", this.el).textContent = error.message;
    }
  }

  async render() {
    const state = $(".render-state", this.el);
    try {
      const { job } = await api(`render/${this.entry.job}`, {});
      state.textContent = `rendering (job ${job})…`;
      page.waitForMedia(this.entry.job, state);
    } catch (error) {
      state.textContent = error.message;
    }
  }
}

// -- the page --------------------------------------------------------------------------------

const page = {
  timings: {},  // performance.now() of each stage of loading the page and its clips (bench/review.py)
  viewers: {},
  entries: [],

  async refresh(early) {
    const overview = (early && (await early)) || (await api("overview"));
    this.entries = overview.jobs;
    $("#engine").textContent = `${overview.meshes.length} mesh(es), ${overview.jobs.length} version(s)`;
    const meshes = $("#meshes");
    meshes.replaceChildren(...overview.meshes.map((m) => {
      const li = document.createElement("li");
      li.textContent = `${m.mesh}: ${m.vertices} vertices, ${m.handles.length} handles, ${m.poses.length} poses`;
      return li;
    }));
    const body = $("#jobs tbody");
    body.replaceChildren(...overview.jobs.map((entry) => this.row(entry)));
    $("#empty").hidden = overview.jobs.length > 0;
    document.body.dataset.jobs = String(overview.jobs.length);
    return overview;
  },

  row(entry) {
    const f = entry.figures || {};
    const tr = document.createElement("tr");
    tr.dataset.job = entry.job;
    tr.className = entry.known ? "" : "gone";
    for (const slot of ["A", "B"]) if (this.viewers[slot]?.entry?.job === entry.job) tr.classList.add(`shown-${slot}`);
    const cells = [entry.job, entry.kind, entry.mesh || "", f.frames != null ? `${f.frames} @ ${f.fps}` : "",
      fmt.pct(f.max_strain), fmt.deg(f.knee_flexion), fmt.len(f.max_foot_slide), warnings(f)];
    cells.forEach((text, i) => {
      const td = document.createElement("td");
      td.textContent = text;
      if (i === 7) { td.className = "warn"; td.title = text; }
      tr.append(td);
    });
    const review = document.createElement("td");
    if (entry.review?.status) {
      const badge = document.createElement("span");
      badge.className = `badge ${entry.review.status}`;
      badge.textContent = entry.review.status.replace("_", " ");
      review.append(badge, " ");
    }
    if (entry.review?.notes.length) review.append(`${entry.review.notes.length} note(s)`);
    tr.append(review);
    const view = document.createElement("td");
    for (const slot of ["A", "B"]) {
      const button = document.createElement("button");
      button.textContent = slot;
      button.className = `show-${slot}`;
      button.disabled = !entry.media.glb && (entry.evicted || !entry.known);
      button.onclick = () => this.show(slot, entry);
      view.append(button);
    }
    tr.append(view);
    return tr;
  },

  async show(slot, entry) {
    await this.viewers[slot].load(entry);
    for (const tr of document.querySelectorAll("#jobs tbody tr")) {
      tr.classList.toggle(`shown-${slot}`, tr.dataset.job === entry.job);
    }
  },

  async waitForMedia(job, state) {
    for (let i = 0; i < 600; i++) {
      await new Promise((r) => setTimeout(r, 2000));
      await this.refresh();
      const entry = this.entries.find((e) => e.job === job);
      if (entry?.media.mp4 && entry.media.sheet) {
        state.textContent = "";
        for (const viewer of Object.values(this.viewers)) if (viewer.entry?.job === job) viewer.showMedia(entry);
        return;
      }
    }
  },

  async start() {
    this.timings.scripts = performance.now();
    const template = $("#pane-template");
    for (const slot of ["A", "B"]) {
      const article = template.content.firstElementChild.cloneNode(true);
      article.dataset.slot = slot;
      $("#panes").append(article);
      this.viewers[slot] = new Viewer(slot, article);
    }
    this.timings.viewers = performance.now();
    const [a, b] = [this.viewers.A, this.viewers.B];
    a.listeners.push((frame) => { if ($("#sync").checked && b.frames) b.setFrame(frame % b.frames); });
    document.addEventListener("keydown", (e) => {
      if (e.target.closest("textarea, input[type=text]")) return;
      if (e.key === " ") { e.preventDefault(); a.playing ? a.pause() : a.play(); }
      if (e.key === ",") a.step(-1);
      if (e.key === ".") a.step(1);
    });
    try {
      const overview = await this.refresh(window.early?.overview);
      this.timings.listed = performance.now();
      const viewable = overview.jobs.filter((e) => e.known && !e.evicted);
      if (viewable.length) await this.show("A", viewable[viewable.length - 1]);
      if (viewable.length > 1) await this.show("B", viewable[viewable.length - 2]);
      document.body.dataset.state = "ready";
    } catch (error) {
      $("#engine").textContent = error.message;
      document.body.dataset.state = "error";
    }
  },
};

window.rigless = page;
page.start();
