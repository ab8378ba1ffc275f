// The arm scene in one perspective 3D view (three.js, vendored under /static/vendor/three).
// The MuJoCo model's own geometry arrives once (welcome.scene.geometry); body poses arrive with
// every frame ("poses": [x, y, z, qw, qx, qy, qz] per moving body). MuJoCo's frame is kept: z up.
// Mouse: left-drag on empty space orbits, right-drag pans, the wheel zooms. Left-drag on any
// moving body of the robot grabs it where the mouse hit it (as MuJoCo's viewer selects a body,
// with a few pixels of tolerance): the target point moves in the vertical plane facing the
// camera through the grab point (hold Shift: the horizontal plane), and the server pulls the
// grab point toward it with MuJoCo's perturbation spring. Releasing the mouse lets go at once.
// During a replay the replayed torques move the body: the plane then moves with them (it passes
// through where the replay, left alone, puts the grab point now: the tracked run's pose, offset
// as at the grab), so what the mouse cannot show, the depth along the view, is left to the
// replay; a body at rest keeps MuJoCo's fixed plane.
//
// Read-only hook for tests and accessibility tools:
//   window.incremp.screen(name) -> {x, y, visible} in page pixels for the current camera, or null;
//   names: "ee" (end effector), "target" (the ball), "grab" (the held point), "drag" (the
//   mouse's target point), "base", "body:NAME" (the centre of a moving body's geometry).
// Small API for other panels (e.g. robot_panel.js): window.incrempScene.arrow(name, from, vector,
// color) draws (or with vector null removes) an arrow in world coordinates.
import * as THREE from "three";
import { OrbitControls } from "/static/vendor/three/OrbitControls.js";

const COLORS = { desired: 0x111111, robot: 0x2563eb, human: 0xea7a16, ball: 0xd92d20 };

let canvas = null;
let renderer = null;
let camera = null;
let controls = null;
let scene3 = null;
let api = null;
let info = null;
let lastState = null;
const bodies = []; // THREE.Group per moving body (live robot)
const ghost = []; // translucent copy posed at the plan
const pickMeshes = []; // meshes of the live robot's moving bodies (userData.body: their index)
let grabIndex = -1; // the tool site's body (the end-effector marker belongs to it)
let paths = {};
let ball = null;
let ballHalo = null;
let eeMarker = null;
let band = null;
let bandMarker = null;
let tube = null; // the +-2 sigma tube of p(tau | c): translucent spheres along its mean path
const TUBE_EVERY = 20;
// {body, local: the grab point in the body's frame, normal and through: the plane's normal and a
// point of it, offset: the plane's offset from the replay's grab point (null: a fixed plane),
// ndc: the mouse, target: Vector3, grab: world at the grab}
let drag = null;
let frames = 0;
let posedStep = null;
let dirty = true; // render on demand: after a state, a camera move, a drag or a resize

function decode(b64, Type) {
  const bin = atob(b64);
  const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new Type(bytes.buffer);
}

function geometryOf(g, meshes) {
  const s = g.size;
  switch (g.type) {
    case "sphere":
      return new THREE.SphereGeometry(s[0], 24, 16);
    case "ellipsoid": {
      const geo = new THREE.SphereGeometry(1, 24, 16);
      geo.scale(s[0], s[1], s[2]);
      return geo;
    }
    case "capsule":
      return new THREE.CapsuleGeometry(s[0], 2 * s[1], 8, 16).rotateX(Math.PI / 2);
    case "cylinder":
      return new THREE.CylinderGeometry(s[0], s[0], 2 * s[1], 24).rotateX(Math.PI / 2);
    case "box":
      return new THREE.BoxGeometry(2 * s[0], 2 * s[1], 2 * s[2]);
    case "plane":
      return new THREE.PlaneGeometry(2 * (s[0] || 5), 2 * (s[1] || 5));
    case "mesh": {
      const m = meshes[String(g.mesh)];
      const geo = new THREE.BufferGeometry();
      geo.setAttribute("position", new THREE.BufferAttribute(decode(m.vert, Float32Array), 3));
      geo.setIndex(new THREE.BufferAttribute(decode(m.face, Int32Array), 1));
      geo.computeVertexNormals();
      return geo;
    }
    default:
      return null; // hfield and others: not drawn (see docs/web.md)
  }
}

function material(rgba, ghostly) {
  const opacity = ghostly ? 0.22 : rgba[3];
  // Lambert shading: SwiftShader runs every fragment shader on the CPU, and the physically based
  // MeshStandardMaterial costs several times more per pixel for no gain in this view
  return new THREE.MeshLambertMaterial({
    color: new THREE.Color(rgba[0], rgba[1], rgba[2]),
    transparent: opacity < 1, opacity, depthWrite: !ghostly,
  });
}

function setQuat(obj, q) {
  obj.quaternion.set(q[1], q[2], q[3], q[0]); // MuJoCo: w, x, y, z
}

const FLOOR = 0xdde1e7;

function isFloor(g) {
  // the ground: a plane of the world body facing up
  if (g.type !== "plane" || g.body >= 0) return false;
  const up = new THREE.Vector3(0, 0, 1).applyQuaternion(new THREE.Quaternion(g.quat[1], g.quat[2], g.quat[3], g.quat[0]));
  return up.z > 0.99;
}

function addFloor(g) {
  // the floor is the clear colour and a grid on it (1.2 scene extents around the scene, 10 cm
  // squares), not a plane: it was the largest surface of every frame, and SwiftShader pays for
  // every fragment drawn (an unlit plane cost ~5 ms a frame, docs/web.md); the clear is free
  const half = Math.min(g.size[0] || 5, g.size[1] || 5, Math.ceil(12 * info.geometry.camera.extent) / 10);
  scene3.background = new THREE.Color(FLOOR);
  const grid = new THREE.GridHelper(2 * half, Math.round(20 * half), 0xb0b6c3, 0xc6ccd5);
  grid.rotateX(Math.PI / 2);
  grid.position.fromArray(g.pos).add(new THREE.Vector3(0, 0, 0.001));
  scene3.add(grid);
}

function buildScene(geometry) {
  scene3 = new THREE.Scene();
  scene3.background = new THREE.Color(0xf4f6fa);
  scene3.add(new THREE.HemisphereLight(0xffffff, 0x8090a0, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(1.5, -1.0, 3.0);
  scene3.add(sun);
  grabIndex = geometry.bodies.indexOf(info.grab_body);
  for (const name of geometry.bodies) {
    const live = new THREE.Group();
    live.name = name;
    const g2 = new THREE.Group();
    scene3.add(live, g2);
    bodies.push(live);
    ghost.push(g2);
  }
  let floor = false;
  for (const g of geometry.geoms) {
    if (!floor && isFloor(g)) {
      floor = true;
      addFloor(g);
      continue;
    }
    const geo = geometryOf(g, geometry.meshes);
    if (!geo) continue;
    const mesh = new THREE.Mesh(geo, material(g.rgba, false));
    mesh.position.fromArray(g.pos);
    setQuat(mesh, g.quat);
    if (g.body < 0) {
      scene3.add(mesh);
      continue;
    }
    bodies[g.body].add(mesh);
    mesh.userData.body = g.body;
    pickMeshes.push(mesh);
    const gm = new THREE.Mesh(geo, material([0.35, 0.55, 0.95, 1], true));
    gm.position.copy(mesh.position);
    gm.quaternion.copy(mesh.quaternion);
    ghost[g.body].add(gm);
  }
  for (const key of ["desired", "robot", "human"]) {
    const tube = new THREE.Mesh(new THREE.BufferGeometry(),
      new THREE.MeshBasicMaterial({ color: COLORS[key], transparent: key === "desired",
        opacity: key === "desired" ? 0.6 : 1 }));
    tube.frustumCulled = false;
    scene3.add(tube);
    paths[key] = tube;
  }
  paths.live = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: 0x000000 }));
  paths.live.frustumCulled = false;
  scene3.add(paths.live);
  const r = info.ball_radius;
  ball = new THREE.Mesh(new THREE.SphereGeometry(r, 24, 16),
    new THREE.MeshLambertMaterial({ color: COLORS.ball }));
  ballHalo = new THREE.Mesh(new THREE.SphereGeometry(info.success_distance, 24, 16),
    new THREE.MeshBasicMaterial({ color: COLORS.ball, wireframe: true, transparent: true,
      opacity: 0.25 }));
  ball.visible = ballHalo.visible = false;
  scene3.add(ball, ballHalo);
  // opaque, in the colour the translucent rings had over the floor (no blending per fragment)
  tube = new THREE.LineSegments(new THREE.BufferGeometry(),
    new THREE.LineBasicMaterial({ color: 0x9db4ef }));
  tube.frustumCulled = false;
  scene3.add(tube);
  // the end effector's handle: drawn over the links (no depth test) and picked first, so that
  // the hand can be grabbed even where a link hides it
  eeMarker = new THREE.Mesh(new THREE.SphereGeometry(0.016, 16, 12),
    new THREE.MeshBasicMaterial({ color: 0xfacc15, depthTest: false }));
  eeMarker.renderOrder = 10;
  scene3.add(eeMarker);
  band = new THREE.Line(new THREE.BufferGeometry().setAttribute("position",
    new THREE.BufferAttribute(new Float32Array(6), 3)), new THREE.LineBasicMaterial({ color: 0xea7a16 }));
  band.frustumCulled = false;
  bandMarker = new THREE.Mesh(new THREE.SphereGeometry(0.01, 12, 8),
    new THREE.MeshBasicMaterial({ color: 0xea7a16 }));
  band.visible = bandMarker.visible = false;
  scene3.add(band, bandMarker);
}

function defaultCamera(cam) {
  const az = THREE.MathUtils.degToRad(cam.azimuth);
  const el = THREE.MathUtils.degToRad(cam.elevation);
  const look = new THREE.Vector3().fromArray(cam.lookat);
  const fwd = new THREE.Vector3(Math.cos(el) * Math.cos(az), Math.cos(el) * Math.sin(az), Math.sin(el));
  camera.position.copy(look).addScaledVector(fwd, -cam.distance);
  controls.target.copy(look);
  controls.update();
}

function resize() {
  // called by a ResizeObserver, never per frame: reading clientWidth after the panel's text
  // changed forces a layout in every frame. The canvas gets whole CSS pixels, and its backing
  // store exactly that many device pixels: a canvas the compositor must scale costs a filtered
  // copy per frame
  const w = Math.max(1, Math.floor(canvas.parentElement.clientWidth || 1000));
  const h = Math.round(Math.min(580, Math.max(360, w * 0.56)));
  if (canvas.style.height !== `${h}px`) canvas.style.height = `${h}px`;
  if (canvas.style.width !== `${w}px`) canvas.style.width = `${w}px`;
  // and it starts on a whole pixel (text above it may end between two)
  const frame = canvas.parentElement;
  const top = frame.getBoundingClientRect().top + window.scrollY - (parseFloat(frame.style.marginTop) || 0);
  const shift = `${(Math.ceil(top) - top).toFixed(3)}px`;
  if ((frame.style.marginTop || "0.000px") !== shift) frame.style.marginTop = shift;
  const ratio = renderer.getPixelRatio();
  if (renderer.domElement.width !== Math.floor(w * ratio) ||
      renderer.domElement.height !== Math.floor(h * ratio)) {
    dirty = true;
    renderer.setSize(w, h, false);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
  }
}

function poseBodies(groups, poses) {
  if (!poses) return;
  for (let i = 0; i < groups.length; i++) {
    const o = 7 * i;
    groups[i].position.set(poses[o], poses[o + 1], poses[o + 2]);
    groups[i].quaternion.set(poses[o + 4], poses[o + 5], poses[o + 6], poses[o + 3]);
  }
}

function setPath(key, path) {
  // a tube 3 mm thick (WebGL lines are one pixel wide); rebuilt only when the path changes
  const tube = paths[key];
  if (tube.userData.path === path) return;
  tube.userData.path = path;
  tube.visible = Boolean(path && path.length > 1);
  if (!tube.visible) return;
  tube.geometry.dispose();
  const curve = new THREE.CatmullRomCurve3(path.map((p) => new THREE.Vector3(...p)));
  tube.geometry = new THREE.TubeGeometry(curve, Math.min(400, 2 * path.length), key === "desired" ? 0.002 : 0.003, 6, false);
}

function setLive(frames) {
  // the streamed path in a preallocated buffer: only the new samples are written
  const line = paths.live;
  const n = frames ? frames.length : 0;
  line.visible = n > 1;
  if (!line.visible) {
    line.userData.n = 0;
    return;
  }
  let attr = line.geometry.getAttribute("position");
  if (!attr || attr.count < n) {
    line.geometry.dispose();
    line.geometry = new THREE.BufferGeometry();
    attr = new THREE.BufferAttribute(new Float32Array(3 * Math.max(n, 2 * (info.n_steps || 512))), 3);
    line.geometry.setAttribute("position", attr);
    line.userData.n = 0;
  }
  const start = Math.min(line.userData.n || 0, n);
  for (let i = start; i < n; i++) attr.setXYZ(i, ...frames[i].ee);
  attr.needsUpdate = true;
  line.geometry.setDrawRange(0, n);
  line.userData.n = n;
}

function liveFrame(state) {
  const f = state.live.frames[state.live.frames.length - 1];
  return f && state.live.phase !== "idle" ? f : null;
}

function update(state) {
  lastState = state;
  dirty = true;
  const f = liveFrame(state);
  posedStep = f ? f.k : null; // the step the bodies are posed at (drawn at the next frame)
  poseBodies(bodies, f ? f.poses : info.rest_poses);
  const ee = f ? f.ee : info.rest[info.rest.length - 1];
  eeMarker.position.fromArray(ee);
  const runs = window.incremp.latestRuns(state, "ee");
  const plan = window.incremp.latestRuns(state, "poses").desired;
  const ballPos = runs.posterior ? runs.posterior.ball : null;
  ball.visible = ballHalo.visible = Boolean(ballPos);
  if (ballPos) {
    ball.position.fromArray(ballPos);
    ballHalo.position.fromArray(ballPos);
  }
  setPath("desired", runs.desired);
  setPath("robot", runs.robot);
  setPath("human", state.live.phase === "replaying" ? null : runs.human);
  paths.live.material.color.set(state.live.phase === "replaying" ? COLORS.human : COLORS.robot);
  setLive(state.live.phase !== "idle" ? state.live.frames : null);
  const showGhost = Boolean(plan && plan.length);
  for (const g of ghost) g.visible = showGhost;
  if (showGhost) {
    const k = f ? Math.min(plan.length - 1, Math.floor(f.k / (info.pose_stride || 1))) : plan.length - 1;
    poseBodies(ghost, plan[k]);
  }
  if (drag) retarget(); // the plan moved the drag plane
  setTube(runs.posterior);
  setText("live-distance", ballPos
    ? `${(100 * Math.hypot(ee[0] - ballPos[0], ee[1] - ballPos[1], ee[2] - ballPos[2])).toFixed(1)} cm`
    : "–");
  updateBand(f);
}

function setTube(posterior) {
  // rings of radius 2 sigma (widest axis) around the mean path, perpendicular to it
  if (tube.userData.posterior === posterior) return;
  tube.userData.posterior = posterior;
  tube.visible = Boolean(posterior && posterior.tube);
  if (!tube.visible) return;
  const ee = posterior.ee;
  const pts = [];
  const up = new THREE.Vector3(0, 0, 1);
  for (let k = 0; k < ee.length; k += TUBE_EVERY) {
    const c = new THREE.Vector3(...ee[k]);
    const next = new THREE.Vector3(...ee[Math.min(ee.length - 1, k + 1)]);
    const prev = new THREE.Vector3(...ee[Math.max(0, k - 1)]);
    let t = next.sub(prev);
    if (t.lengthSq() < 1e-12) t = new THREE.Vector3(1, 0, 0); // at rest: a ring facing x
    t.normalize();
    const a = new THREE.Vector3().crossVectors(t, Math.abs(t.z) > 0.9 ? new THREE.Vector3(1, 0, 0) : up).normalize();
    const b = new THREE.Vector3().crossVectors(t, a);
    const r = posterior.tube[k];
    for (let i = 0; i < 24; i++) {
      for (const j of [i, i + 1]) {
        const ang = (2 * Math.PI * j) / 24;
        pts.push(c.clone().addScaledVector(a, r * Math.cos(ang)).addScaledVector(b, r * Math.sin(ang)));
      }
    }
  }
  tube.geometry.dispose();
  tube.geometry = new THREE.BufferGeometry().setFromPoints(pts);
}

const texts = {};
const textTimers = {};
const TEXT_EVERY_MS = 100; // live readouts change with every state: at most 10 writes/s each
function setText(id, text) {
  // the DOM is touched only when a text changes, and a live readout at most every
  // TEXT_EVERY_MS (each write makes the page repaint and composite, in software here)
  const t = texts[id] || (texts[id] = { shown: null, wanted: null, at: -Infinity });
  t.wanted = text;
  if (t.shown === text || textTimers[id]) return;
  const wait = t.at + TEXT_EVERY_MS - performance.now();
  const write = () => {
    textTimers[id] = null;
    const el = document.getElementById(id);
    if (!el || t.shown === t.wanted) return;
    t.shown = t.wanted;
    t.at = performance.now();
    el.textContent = t.wanted;
  };
  if (wait <= 0) write();
  else textTimers[id] = setTimeout(write, wait);
}

const grabPoint = new THREE.Vector3();
function grabWorld() {
  if (!drag) return null;
  return bodies[drag.body].localToWorld(grabPoint.copy(drag.local));
}

function updateBand(f) {
  const p = grabWorld();
  band.visible = bandMarker.visible = Boolean(p);
  let text = "";
  if (p) {
    const attr = band.geometry.getAttribute("position"); // reused: no allocation per frame
    attr.setXYZ(0, p.x, p.y, p.z);
    attr.setXYZ(1, drag.target.x, drag.target.y, drag.target.z);
    attr.needsUpdate = true;
    bandMarker.position.copy(drag.target);
    const force = f && f.input && lastState.live.phase === "replaying" ? Math.hypot(...f.input) : 0;
    const what = drag.body === grabIndex ? "the hand" : `the ${info.geometry.bodies[drag.body].replace(/_/g, " ")}`;
    text = `holding ${what} · ${force.toFixed(1)} N` +
      (lastState.live.phase === "replaying" ? "" : " (the force acts during a replay: press Run or Enter)");
  }
  setText("keys", text);
}

function render() {
  if (!renderer || !dirty) return;
  dirty = false;
  if (lastState) updateBand(liveFrame(lastState));
  renderer.render(scene3, camera);
  frames++;
}

// -- mouse ---------------------------------------------------------------------------------

const ray = new THREE.Raycaster();

function ndc(e) {
  const r = canvas.getBoundingClientRect();
  return new THREE.Vector2(((e.clientX - r.left) / r.width) * 2 - 1,
    -((e.clientY - r.top) / r.height) * 2 + 1);
}

function planeNormal(horizontal) {
  // MuJoCo's mjv_movePerturb aligned to the camera's heading only: a vertical plane facing the
  // camera (normal = its horizontal forward, taken from the camera at each grab), or the ground
  // plane with Shift
  if (horizontal) return new THREE.Vector3(0, 0, 1);
  const fwd = new THREE.Vector3();
  camera.getWorldDirection(fwd);
  fwd.z = 0;
  if (fwd.lengthSq() < 1e-9) fwd.set(1, 0, 0);
  return fwd.normalize();
}

const planGrab = new THREE.Vector3();
const planQuat = new THREE.Quaternion();
function planPoint(d, step = null) {
  // where the replay, left alone, takes the grab point at ``step`` (default: the newest state):
  // the tracked run's pose of the body (the replay repeats its torques), else the plan's; null
  // without either or outside a replay
  const st = lastState;
  const f = st && liveFrame(st);
  const runs = window.incremp.latestRuns(st, "poses");
  const poses = runs.robot && runs.robot.length ? runs.robot : runs.desired;
  if (!f || st.live.phase !== "replaying" || !poses || !poses.length) return null;
  const k = step === null ? f.k : step;
  const p = poses[Math.min(poses.length - 1, Math.floor(k / (info.pose_stride || 1)))];
  const o = 7 * d.body;
  planQuat.set(p[o + 4], p[o + 5], p[o + 6], p[o + 3]);
  return planGrab.copy(d.local).applyQuaternion(planQuat).add(new THREE.Vector3(p[o], p[o + 1], p[o + 2]));
}

function anchor(d, point, step = null) {
  // the plane passes through ``point`` now, and later through the replay's grab point plus the
  // same offset (held where it was when there is no replay to follow); ``step``: the state
  // ``point`` belongs to (a grab: the drawn one)
  const plan = planPoint(d, step);
  d.through = point.clone();
  d.offset = plan ? point.clone().sub(plan) : null;
}

const plane = new THREE.Plane();
const sentTarget = new THREE.Vector3(Infinity, 0, 0);
function retarget() {
  // the mouse's ray on the drag plane: through the plan's grab point (plus the offset at the
  // grab) with the grab's camera-aligned normal; sent when it moved by a tenth of a millimetre
  const plan = planPoint(drag);
  if (plan && !drag.offset) drag.offset = drag.through.clone().sub(plan); // a replay started
  else if (plan) drag.through.copy(plan).add(drag.offset);
  plane.setFromNormalAndCoplanarPoint(drag.normal, drag.through);
  ray.setFromCamera(drag.ndc, camera);
  const hit = ray.ray.intersectPlane(plane, new THREE.Vector3());
  if (!hit) return;
  drag.target.copy(hit);
  dirty = true;
  if (hit.distanceTo(sentTarget) > 1e-4) send();
}

const TOLERANCE_PX = [0, 5, 10]; // rings of picking rays around the click (8 rays each)
function pick(e) {
  // the end-effector handle, else the nearest robot body under the mouse; or within a few pixels
  // of it (the hand is small)
  const r = canvas.getBoundingClientRect();
  for (const radius of TOLERANCE_PX) {
    for (let i = 0; i < (radius ? 8 : 1); i++) {
      const a = (i * Math.PI) / 4;
      const x = e.clientX + radius * Math.cos(a);
      const y = e.clientY + radius * Math.sin(a);
      ray.setFromCamera(new THREE.Vector2(((x - r.left) / r.width) * 2 - 1,
        -((y - r.top) / r.height) * 2 + 1), camera);
      const handle = ray.intersectObject(eeMarker, false);
      if (handle.length) return { body: grabIndex, point: handle[0].point.clone() };
      const hits = ray.intersectObjects(pickMeshes, false);
      if (hits.length) return { body: hits[0].object.userData.body, point: hits[0].point.clone() };
    }
  }
  return null;
}

function onDown(e) {
  if (e.button !== 0 || !lastState || !bodies.length) return;
  // picked on the scene as last drawn (what the person aimed at): the hit point and the grab
  // point in the body's frame both come from the drawn poses (matrixWorld), never from a newer
  // state the page has not drawn yet, which would put the grab point off the body
  const hit = pick(e);
  if (!hit || hit.body < 0) return; // orbit
  e.preventDefault();
  e.stopImmediatePropagation();
  controls.enabled = false;
  canvas.setPointerCapture(e.pointerId);
  const d = { body: hit.body, local: hit.point.clone().applyMatrix4(bodies[hit.body].matrixWorld.clone().invert()),
    normal: planeNormal(e.shiftKey), ndc: ndc(e), target: hit.point.clone(),
    grab: hit.point.clone(), shift: e.shiftKey };
  anchor(d, hit.point, posedStep);
  drag = d;
  send();
}

function onMove(e) {
  if (!drag) return;
  if (e.shiftKey !== drag.shift) { // switch planes through the current target point
    drag.normal = planeNormal(e.shiftKey);
    anchor(drag, drag.target);
    drag.shift = e.shiftKey;
  }
  drag.ndc = ndc(e);
  retarget();
}

function onUp() {
  if (!drag) return;
  drag = null;
  sentTarget.set(Infinity, 0, 0);
  controls.enabled = true;
  api.sendInput({ type: "drag", target: null });
  window.incremp.redraw();
}

function send() {
  const r = (v) => [v.x, v.y, v.z].map((x) => Math.round(x * 1e5) / 1e5);
  // body + grab: the grabbed body and the grab point in its frame (MuJoCo's mjvPerturb.select
  // and localpos), taken from the pose the person saw when grabbing
  sentTarget.copy(drag.target);
  api.sendInput({ type: "drag", target: r(drag.target), grab: r(drag.local),
    body: info.geometry.bodies[drag.body] });
  window.incremp.redraw();
}

// -- the read-only screen hook ----------------------------------------------------------------

function screenOf(p) {
  if (!p || !camera) return null;
  const v = (p.isVector3 ? p.clone() : new THREE.Vector3(...p)).project(camera);
  const r = canvas.getBoundingClientRect();
  return { x: r.left + ((v.x + 1) / 2) * r.width, y: r.top + ((1 - v.y) / 2) * r.height,
    visible: v.z > -1 && v.z < 1 && Math.abs(v.x) <= 1 && Math.abs(v.y) <= 1 };
}

function drawn(o) {
  return new THREE.Vector3().setFromMatrixPosition(o.matrixWorld);
}

const box = new THREE.Box3();
function bodyCentre(name) {
  // the centre of a body's drawn geometry (its bounding box), e.g. to aim at a link
  const i = info.geometry.bodies.indexOf(name);
  if (i < 0 || !bodies[i].children.length) return null;
  box.makeEmpty();
  for (const mesh of bodies[i].children) {
    if (!mesh.geometry.boundingBox) mesh.geometry.computeBoundingBox();
    box.union(mesh.geometry.boundingBox.clone().applyMatrix4(mesh.matrixWorld));
  }
  return box.getCenter(new THREE.Vector3());
}

function named(name) {
  if (!lastState) return null;
  if (name.startsWith("body:")) return screenOf(bodyCentre(name.slice(5)));
  switch (name) {
    // as drawn (the matrices of the last frame): where the person sees them and picking finds them
    case "ee": return screenOf(drawn(eeMarker));
    case "target": return ball.visible ? screenOf(drawn(ball)) : null;
    case "grab": return screenOf(grabWorld());
    case "drag": return drag ? screenOf(drag.target) : null;
    case "base": return bodies.length ? screenOf(drawn(bodies[0])) : null;
    default: return null;
  }
}

// -- arrows for other panels (e.g. a measured contact force) ---------------------------------

const arrows = {};
function arrow(name, from, vector, color = 0xd92d20) {
  // an arrow from ``from`` along ``vector`` (world coordinates, m); vector null removes it
  let a = arrows[name];
  if (!vector) {
    if (a) { scene3.remove(a); a.dispose(); delete arrows[name]; dirty = true; }
    return;
  }
  const v = new THREE.Vector3(...vector);
  const length = v.length();
  if (!a) {
    a = arrows[name] = new THREE.ArrowHelper(new THREE.Vector3(1, 0, 0), new THREE.Vector3(), 1, color);
    scene3.add(a);
  }
  a.position.set(...from);
  if (length > 1e-9) a.setDirection(v.divideScalar(length));
  a.setLength(Math.max(length, 1e-3), Math.min(0.03, 0.3 * length), Math.min(0.015, 0.15 * length));
  a.setColor(color);
  dirty = true;
}

// context sliders (the text box stays: typing works too); a slider's change previews the context
function buildSliders() {
  const box = document.getElementById("sliders");
  if (!box || box.childElementCount) return;
  info.context_names.forEach((name, i) => {
    const [lo, hi] = info.context_range[i];
    const row = document.createElement("label");
    row.className = "slider";
    row.textContent = name.replace("_", "–");
    const input = Object.assign(document.createElement("input"), {
      type: "range", min: lo, max: hi, step: (hi - lo) / 100, value: (lo + hi) / 2 });
    input.dataset.testid = `slider-${name}`;
    input.addEventListener("input", () => {
      const text = document.getElementById("context");
      const values = [...box.querySelectorAll("input")].map((x) => Number(x.value).toFixed(2));
      text.value = values.join(", ");
      text.dispatchEvent(new Event("input"));
    });
    row.appendChild(input);
    box.appendChild(row);
  });
}

function init(c, state, sendApi) {
  canvas = c;
  info = state.scene;
  api = sendApi;
  // an opaque canvas without stencil: the compositor need not blend it with the page
  renderer = new THREE.WebGLRenderer({ canvas, antialias: false, alpha: false, stencil: false,
    powerPreference: "high-performance" });
  // at most one pixel per CSS pixel: SwiftShader (and small GPUs) pay per fragment
  renderer.setPixelRatio(Number(new URLSearchParams(location.search).get("pixelratio")) ||
    Math.min(1, window.devicePixelRatio || 1));
  const cam = info.geometry.camera;
  camera = new THREE.PerspectiveCamera(cam.fovy, 1.6, cam.extent * 0.01, cam.extent * 50);
  camera.up.set(0, 0, 1);
  controls = new OrbitControls(camera, canvas);
  controls.enableDamping = false;
  controls.addEventListener("change", () => { dirty = true; });
  buildScene(info.geometry);
  buildSliders();
  defaultCamera(cam);
  resize();
  new ResizeObserver(() => resize()).observe(canvas.parentElement);
  canvas.addEventListener("pointerdown", onDown, { capture: true });
  canvas.addEventListener("pointermove", onMove);
  canvas.addEventListener("pointerup", onUp);
  canvas.addEventListener("pointercancel", onUp);
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  window.addEventListener("blur", onUp);
  update(state);
  // compile every shader now (the rubber band, tau_HR...), not in the middle of a replay
  for (const o of [band, bandMarker, paths.human, ball, ballHalo]) o.visible = true;
  renderer.compile(scene3, camera);
  update(state);
  renderer.setAnimationLoop(render);
}

window.incrempScene = {
  init,
  draw: update,
  screen: named,
  frames: () => frames,
  dragging: () => drag !== null,
  grabbed: () => (drag ? info.geometry.bodies[drag.body] : null),
  arrow,
  camera: () => ({ position: camera.position.toArray(), target: controls.target.toArray() }),
  resetCamera: () => defaultCamera(info.geometry.camera),
  setPixelRatio: (r) => { renderer.setPixelRatio(r); resize(); dirty = true; },
  scene: () => scene3, // robot_panel.js draws the force arrow into it
};
window.incremp.screen = named;
// the module may load after the welcome message: initialise then
if (window.incremp.state.scene && !window.incremp.state.sceneReady) {
  init(document.getElementById("canvas"), window.incremp.state, {
    send: window.incremp.send, sendInput: window.incremp.sendInput });
  window.incremp.state.sceneReady = true;
}
