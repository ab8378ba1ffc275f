// The robot safety panel of `incremp teach franka` / `teach fr3-sim` (active only when the
// welcome message's scene has `safety`): the hold-to-teach deadman (Space, or the held button;
// a heartbeat every 20 ms while it is down), Stop (any phase; Escape), Recover, Move to start,
// the error banner, the plan preview with its Move / Cancel confirm, and the external force at
// the hand drawn as an arrow in the 3D view.
//
// Hooks it relies on (the page's own files are otherwise untouched):
//   app.js calls window.incrempPanel.onMessage(m) for every server message;
//   arm3d.js exposes window.incrempScene.scene() (its THREE.Scene), for the arrow;
//   arm.html loads this module after arm3d.js.
// Read-only hook for tests: window.incrempPanel.state() -> {held, beats, maxGapMs, safety, plan,
// force, active}.
import * as THREE from "three";

const $ = (id) => document.getElementById(id);
const FORCE_SCALE = 0.02; // m of arrow per N
const MAX_ARROW = 0.5; // m

const panel = {
  active: false,
  held: false, // the page's deadman (key or button) is down
  keyDown: false,
  buttonDown: false,
  beats: 0,
  maxGap: 0, // ms: the longest gap between two heartbeats sent (a busy page beats late)
  lastBeat: 0,
  timer: null,
  safety: null,
  plan: null,
  force: null,
  arrow: null,
  hooked: false,
};

function send(message) {
  return window.incremp && window.incremp.send(message);
}

function ensureCss() {
  if (document.querySelector("link[data-robot-panel]")) return;
  const link = document.createElement("link");
  link.rel = "stylesheet";
  link.href = "/static/robot_panel.css";
  link.dataset.robotPanel = "1";
  document.head.appendChild(link);
}

const HINT = {
  real: "Choose a target point for the hand and press <b>Run</b>: the plan appears (the blue " +
    "ghost, the dark path) and <b>nothing moves</b> until you hold <b>Space</b> (or the " +
    "<b>Hold to teach</b> button) and press <b>Move</b>. The first run of a target is a slow " +
    "rehearsal, then the arm tracks τ<sub>D</sub>. Then hold Space and press <b>Run</b> (or " +
    "Enter): the recorded torques are replayed while you <b>push the arm by hand</b>; the red " +
    "arrow is the force the robot feels. Release Space, press <b>STOP</b> (Escape) or close " +
    "the page to stop it at once. <b>Accept</b> keeps τ<sub>D</sub>, <b>Undo</b> takes the " +
    "last target back, <b>Discard</b> teaches this one again.",
  sim: "The FR3, simulated in MuJoCo: the same procedure as on the real robot. Choose a " +
    "target and press <b>Run</b>; hold <b>Space</b> (or the <b>Hold to teach</b> button) and " +
    "press <b>Move</b> to run the plan (the first run of a target is a slow rehearsal). Then " +
    "grab the hand with the mouse, keep Space held and press <b>Run</b> (or Enter): the spring " +
    "to your mouse pushes the arm while its torques are replayed. Releasing Space, " +
    "<b>STOP</b> (Escape) or closing the page stops it. <b>Accept</b> / <b>Undo</b> / " +
    "<b>Discard</b> as on the arm page.",
};

function relabel(safety) {
  // the arm page's texts name the ladder's ball: say what this console teaches
  const h1 = document.querySelector("header h1");
  if (h1) h1.textContent = safety.real ? "Teach the Franka FR3 to reach a point"
    : "Teach the simulated FR3 to reach a point";
  const hint = document.querySelector("header .hint");
  if (hint) hint.innerHTML = safety.real ? HINT.real : HINT.sim;
  const label = document.querySelector("label[for=context]");
  if (label) label.textContent = "Target of the hand (x, y, z in m)";
  document.title = safety.real ? "incremp · teach the Franka" : "incremp · teach the FR3 (simulated)";
}

function build(safety) {
  ensureCss();
  relabel(safety);
  const aside = document.querySelector("aside");
  if (!aside || $("robot-panel")) return;
  const box = document.createElement("section");
  box.id = "robot-panel";
  box.className = "robot-panel";
  box.innerHTML = `
    <div id="robot-banner" class="robot-banner" data-testid="robot-banner" role="alert" hidden>
      <span id="robot-banner-text"></span>
      <button id="robot-banner-recover" data-testid="banner-recover">Recover</button>
    </div>
    <div class="robot-row">
      <button id="robot-stop" class="robot-stop" data-testid="robot-stop"
        title="stop the robot now, in any phase (Escape)">STOP</button>
      <button id="robot-deadman" class="robot-deadman" data-testid="deadman"
        title="the robot moves only while this is held (or Space)">Hold to teach (Space)</button>
    </div>
    <p id="robot-deadman-state" class="robot-deadman-state" data-testid="deadman-state"
      data-held="false">deadman released: the robot does not move</p>
    <div id="robot-plan" class="robot-plan" data-testid="plan" hidden>
      <p id="robot-plan-text"></p>
      <div class="robot-row">
        <button id="robot-confirm" class="primary" data-testid="confirm"
          title="run the plan shown (hold the deadman)">Move</button>
        <button id="robot-cancel" data-testid="cancel" title="do not run it: the context ends">Cancel</button>
      </div>
    </div>
    <div id="robot-resume" class="robot-plan" data-testid="resume-box" hidden>
      <p id="robot-resume-text"></p>
      <div class="robot-row">
        <button id="robot-resume-run" class="primary" data-testid="resume"
          title="go on with this context: its plan is shown again (nothing moves yet)">Resume</button>
        <button id="robot-resume-end" data-testid="end-context"
          title="end this context (its iterations stay in the store)">End context</button>
      </div>
    </div>
    <div class="robot-row">
      <button id="robot-recover" data-testid="recover" title="clear a stop or a robot error">Recover</button>
      <button id="robot-move-to-start" data-testid="move-to-start"
        title="move the arm slowly to the plan's start (hold the deadman)">Move to start</button>
    </div>
    <p class="small muted">External force at the hand: <b id="robot-force" data-testid="force">–</b>
      <span id="robot-speed"></span></p>`;
  aside.insertBefore(box, aside.firstChild);
  $("robot-stop").addEventListener("click", () => send({ type: "stop" }));
  $("robot-recover").addEventListener("click", () => window.incremp.command({ type: "recover" }));
  $("robot-banner-recover").addEventListener("click", () => window.incremp.command({ type: "recover" }));
  $("robot-move-to-start").addEventListener("click", () =>
    window.incremp.command({ type: "move_to_start" }));
  $("robot-confirm").addEventListener("click", () => window.incremp.command({ type: "confirm" }));
  $("robot-cancel").addEventListener("click", () => window.incremp.command({ type: "cancel" }));
  $("robot-resume-run").addEventListener("click", () => window.incremp.command({ type: "run" }));
  $("robot-resume-end").addEventListener("click", () => window.incremp.command({ type: "cancel" }));
  const dm = $("robot-deadman");
  dm.addEventListener("pointerdown", (e) => {
    e.preventDefault();
    dm.setPointerCapture(e.pointerId);
    panel.buttonDown = true;
    setHeld();
  });
  for (const ev of ["pointerup", "pointercancel", "lostpointercapture"]) {
    dm.addEventListener(ev, () => {
      panel.buttonDown = false;
      setHeld();
    });
  }
  panel.safety = safety;
}

function setHeld() {
  // a read-only view cannot hold the deadman (the server refuses it): it sends nothing
  const mine = window.incremp.state.role === "controller";
  const held = mine && (panel.keyDown || panel.buttonDown);
  if (held === panel.held) return;
  panel.held = held;
  send({ type: "deadman", down: held });
  clearInterval(panel.timer);
  panel.timer = null;
  if (held) {
    const period = 1000 * ((panel.safety && panel.safety.heartbeat_period) || 0.02);
    panel.lastBeat = performance.now();
    panel.timer = setInterval(() => {
      const now = performance.now();
      panel.maxGap = Math.max(panel.maxGap, now - panel.lastBeat);
      panel.lastBeat = now;
      panel.beats++;
      send({ type: "heartbeat" });
    }, period);
  }
  render();
}

function releaseAll() {
  panel.keyDown = false;
  panel.buttonDown = false;
  setHeld();
}

function wireKeys() {
  window.addEventListener("keydown", (e) => {
    if (!panel.active) return;
    if (e.key === "Escape") {
      send({ type: "stop" });
      return;
    }
    if (e.code !== "Space" && e.key !== " ") return;
    if (document.activeElement === $("context")) return; // typing a context
    e.preventDefault(); // no button click, no scrolling
    if (e.repeat || panel.keyDown) return;
    panel.keyDown = true;
    setHeld();
  }, { capture: true });
  window.addEventListener("keyup", (e) => {
    if (!panel.active || (e.code !== "Space" && e.key !== " ")) return;
    e.preventDefault();
    panel.keyDown = false;
    setHeld();
  }, { capture: true });
  window.addEventListener("blur", releaseAll);
  document.addEventListener("visibilitychange", () => {
    if (document.hidden) releaseAll();
  });
}

function text(id, value) {
  const el = $(id);
  if (el && el.textContent !== value) el.textContent = value;
}

// A stop that outlives the deadman (the Stop button, a fault) until Recover. The deadman's own
// trip (a release, a closed page) is lowered by the next press, so a new page does not repeat it.
function latchedStop(reason) {
  return reason && !reason.startsWith("deadman:") ? ` (${reason})` : "";
}

function render() {
  if (!panel.active) return;
  const st = window.incremp.state;
  const s = st.status || {};
  const safety = panel.safety || {};
  const mine = st.role === "controller";
  const idle = s.phase === "idle";
  const banner = safety.banner;
  const b = $("robot-banner");
  b.hidden = !banner;
  if (banner) {
    b.dataset.level = banner.level;
    text("robot-banner-text", banner.text);
    $("robot-banner-recover").hidden = !banner.recover;
    $("robot-banner-recover").disabled = !(mine && idle);
  }
  const serverHeld = Boolean(safety.deadman);
  const state = $("robot-deadman-state");
  state.dataset.held = String(serverHeld);
  text("robot-deadman-state", serverHeld ? "deadman held: the robot may move"
    : panel.held && safety.stopped ? `the deadman tripped (${safety.stopped}): release it and ` +
      "press again"
    : panel.held ? "deadman down, waiting for the server…"
    : "deadman released: the robot does not move" + latchedStop(safety.stopped));
  $("robot-deadman").classList.toggle("held", panel.held);
  $("robot-recover").disabled = !(mine && idle && s.waiting_for);
  $("robot-move-to-start").disabled = !(mine && idle && s.waiting_for);
  const confirming = s.waiting_for === "confirm";
  const plan = panel.plan;
  $("robot-plan").hidden = !confirming;
  $("robot-confirm").disabled = !(mine && confirming && plan && plan.aligned);
  $("robot-cancel").disabled = !(mine && confirming);
  if (confirming && plan) {
    const speed = plan.rehearsal
      ? `first a slow rehearsal at ${Math.round(100 * plan.speed)} % speed ` +
        `(${plan.rehearsal_duration.toFixed(1)} s), then full speed (${plan.duration.toFixed(1)} s)`
      : `at full speed (${plan.duration.toFixed(1)} s)`;
    const where = plan.aligned
      ? `The arm is ${plan.start_distance.toFixed(3)} rad from its start.`
      : `The arm is ${plan.start_distance.toFixed(2)} rad from the plan's start, more than ` +
        `${Number(plan.max_approach).toFixed(2)} rad: hold the deadman and press Move to start first.`;
    text("robot-plan-text", `The plan is shown (blue ghost, dark path); nothing moves until you ` +
      `hold the deadman and press Move. It runs ${speed}. ${where}`);
    $("robot-plan").dataset.aligned = String(plan.aligned);
  }
  // a motion stopped mid-context: it waits to be resumed (from its last tau_D) or ended
  const resuming = s.waiting_for === "resume";
  $("robot-resume").hidden = !resuming;
  const latched = latchedStop(safety.stopped);
  $("robot-resume-run").disabled = !(mine && resuming && !latched);
  $("robot-resume-end").disabled = !(mine && resuming);
  if (resuming) {
    const c = (s.context || []).map((v) => Number(v).toFixed(3)).join(", ");
    text("robot-resume-text", `The motion stopped; the target (${c}) waits with its ` +
      `${s.iteration} iteration(s) and its last plan kept. ` + (latched
      ? "Press Recover first (the stop is latched), then Resume. "
      : banner && banner.recover ? "Press Recover first (the banner says why), then Resume. "
      : "Resume shows its plan again: nothing moves until you hold the deadman and press " +
        "Move. ") + (s.iterations_left === 0
      ? "Its refinement iterations are used up: Resume tracks its last plan once more, then " +
        "Accept keeps it (Run ends it at the limit). " : "") +
      "End context keeps its iterations in the store, unfinished.");
  }
  const f = panel.force;
  text("robot-force", f ? `${Math.hypot(...f).toFixed(1)} N` : "–");
}

// -- the force arrow in the 3D view ------------------------------------------------------
function hookScene() {
  const scene = window.incrempScene;
  if (panel.hooked || !scene || !scene.scene) return;
  panel.hooked = true;
  const draw = scene.draw;
  scene.draw = (state) => {
    draw(state);
    drawArrow(state);
  };
}

function drawArrow(state) {
  const scene3 = window.incrempScene.scene();
  if (!scene3) return;
  if (!panel.arrow) {
    panel.arrow = new THREE.ArrowHelper(new THREE.Vector3(0, 0, 1), new THREE.Vector3(), 0.1,
      0xd92d20, 0.04, 0.025);
    panel.arrow.name = "external-force";
    scene3.add(panel.arrow);
  }
  const frames = state.live.frames;
  const f = state.live.phase !== "idle" && frames.length ? frames[frames.length - 1] : null;
  const force = f ? (f.force || f.input) : null;
  const n = force ? Math.hypot(...force) : 0;
  panel.arrow.visible = n > 0.5;
  if (!panel.arrow.visible) return;
  const dir = new THREE.Vector3(...force).normalize();
  panel.arrow.position.fromArray(f.ee);
  panel.arrow.setDirection(dir);
  panel.arrow.setLength(Math.min(MAX_ARROW, FORCE_SCALE * n), 0.04, 0.025);
}

function onMessage(m) {
  if (m.type === "welcome") {
    // a new connection starts released: the server's deadman tripped when the old one closed,
    // and only a new press arms it again
    clearInterval(panel.timer);
    panel.timer = null;
    panel.held = panel.keyDown = panel.buttonDown = false;
    panel.active = Boolean(m.scene && m.scene.safety);
    if (!panel.active) return;
    build(m.scene.safety);
    panel.safety = m.scene.safety;
  }
  if (!panel.active) return;
  switch (m.type) {
    case "safety":
      panel.safety = { ...panel.safety, ...m };
      break;
    case "plan":
      panel.plan = m;
      break;
    case "step":
      if (m.force || m.input) panel.force = m.force || m.input;
      break;
    case "robot": { // the measured pose between motions: drawn as the arm at rest
      const info = window.incremp.state.scene;
      if (info && m.poses) {
        info.rest_poses = m.poses;
        info.rest = m.points;
        panel.force = m.force;
        window.incremp.redraw();
      }
      break;
    }
    case "role":
      if (m.role !== "controller") releaseAll();
      break;
    default:
      break;
  }
  hookScene();
  // the status line and buttons of app.js update after this hook: render at the next frame
  requestAnimationFrame(render);
}

window.incrempPanel = {
  onMessage,
  state: () => ({ held: panel.held, beats: panel.beats, maxGapMs: panel.maxGap,
    safety: panel.safety, plan: panel.plan, force: panel.force, active: panel.active }),
};
wireKeys();
// the welcome message may have arrived before this module ran
if (window.incremp && window.incremp.state.scene && window.incremp.state.scene.safety &&
    !panel.active) {
  onMessage({ type: "welcome", scene: window.incremp.state.scene });
}
