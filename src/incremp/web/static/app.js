// incremp teaching page: the websocket, the controls and the measurements shared by every scene.
// The scene script (particle.js, arm.js) registers window.incrempScene = {init, draw, input}.
// No framework, no CDN: this file and the scene script are all the page runs.
"use strict";

(function () {
  const $ = (id) => document.getElementById(id);

  const state = {
    scene: null, // static facts from the server (welcome.scene)
    status: {}, // the latest status message
    role: "connecting",
    latest: {}, // latest context / tracked / iteration / update / undo messages
    prior: null, // {mean, std} of p(tau)
    preview: null, // the latest preview (posterior band for the chosen context)
    live: { phase: "idle", frames: [] }, // robot states streamed during tracking / replay
    input: { keys: new Set(), drag: null },
    errors: [],
    connected: false,
  };
  // Measurements read by people (the stats line) and by the browser tests.
  const stats = {
    stepTimes: [], // arrival times (ms) of replay step messages of the current replay
    replays: [], // per replay: {steps, rate_hz, input_latency_ms: [...]}
    inputLatency: [], // ms from sending an input to the first replay state that applied it
    pending: new Map(), // input id -> send time
    pingMs: [],
    drawMs: [], // time of the latest redraws (ms)
  };
  let nextInputId = 1;
  let ws = null;
  let reconnectDelay = 250;
  let redrawQueued = false;

  function send(message) {
    if (ws && ws.readyState === WebSocket.OPEN) {
      ws.send(JSON.stringify(message));
      return true;
    }
    return false;
  }

  // a person's command: older error messages no longer apply (the error line shows only errors
  // since the last command)
  function command(message) {
    state.errors = [];
    state.note = "";
    updatePanel();
    return send(message);
  }

  function sendInput(message) {
    const id = nextInputId++;
    message.id = id;
    if (state.live.phase === "replaying") stats.pending.set(id, performance.now());
    send(message);
    return id;
  }

  function redraw() {
    if (redrawQueued) return;
    redrawQueued = true;
    requestAnimationFrame(() => {
      redrawQueued = false;
      const t0 = performance.now();
      if (window.incrempScene && state.scene) window.incrempScene.draw(state);
      stats.drawMs.push(performance.now() - t0);
      if (stats.drawMs.length > 200) stats.drawMs.shift();
      updatePanel();
    });
  }

  // What a scene draws, from the latest messages: the preview of a chosen context (between
  // contexts), else the context being taught, its latest tracked run, replay and eq. 1 update,
  // and the model's update once accepted. `key` names the drawn field of a trajectory message
  // ("path" on the particle page, "ee" on the arm page).
  function latestRuns(st, key) {
    const s = st.status || {};
    const L = st.latest || {};
    const out = { posterior: null, context: null, desired: null, robot: null, human: null };
    if (s.waiting_for === "context" && st.preview) {
      out.posterior = st.preview.posterior;
      out.context = st.preview.context;
      out.desired = st.preview.tau_inferred[key];
      return out;
    }
    if (L.context) {
      out.posterior = L.context.posterior;
      out.context = L.context.context;
      out.desired = L.context.tau_inferred[key];
    }
    if (L.update && L.context && L.update.context.join() === L.context.context.join()) {
      out.desired = L.update.tau_final[key];
      out.posterior = L.update.posterior; // p(tau | c) of the updated model
    }
    if (L.tracked) {
      out.desired = L.tracked.tau_desired[key];
      out.robot = L.tracked.tracked[key];
    }
    if (L.iteration && L.iteration.replayed) out.human = L.iteration.replayed[key];
    if (L.iteration && (!L.tracked || L.iteration.index >= L.tracked.index)) {
      out.desired = L.iteration.tau_desired_next[key]; // eq. 1 just moved it
    }
    return out;
  }

  function fmt(x, digits = 3) {
    if (x === null || x === undefined || Number.isNaN(x)) return "–";
    return Number(x).toFixed(digits);
  }

  function parseContext() {
    const text = $("context").value.trim();
    if (!text) return null;
    const parts = text.split(/[\s,;]+/).filter((s) => s.length);
    const values = parts.map(Number);
    const n = state.scene ? state.scene.context_names.length : values.length;
    if (values.length !== n || values.some((v) => !Number.isFinite(v))) return null;
    return values;
  }

  function statusText(s) {
    if (!state.connected) return "disconnected — reconnecting…";
    if (s.error) return "error: " + s.error;
    if (state.role === "viewer") {
      const doing = s.phase !== "idle" ? s.phase
        : s.waiting_for === "decision" ? "waiting for the teacher to run or accept"
        : s.waiting_for === "confirm" ? "waiting for the teacher to confirm the plan"
        : s.waiting_for === "resume" ? "a motion stopped: waiting for the teacher to resume or end"
        : "waiting for the teacher to choose a context";
      return `watching (read-only): ${doing}`;
    }
    const keys = state.scene && state.scene.input === "keys";
    const what = keys
      ? "hold ↑ / ↓ to push the particle"
      : "hold the hand with the mouse and move it; " +
        (state.scene && state.scene.replay === "literal" ? "the arm sags where you let go"
          : "the arm stays where you let go");
    if (s.phase === "tracking") return "tracking: the robot follows τ_D";
    if (s.phase === "replaying") return "replaying: " + what;
    if (s.waiting_for === "decision") {
      return keys
        ? "your turn: Run to replay and push again, or Accept to keep τ_D"
        : "your turn: press Run (or grab the hand and press Enter) to replay while you guide " +
          "it; or Accept to keep τ_D";
    }
    if (s.waiting_for === "context" && state.offer) {
      return "the accept was refused: Merge it into the current model (M), Keep it aside (K), " +
        "or choose a context and press Run";
    }
    if (s.waiting_for === "context") return "choose a context and press Run";
    if (s.waiting_for === "confirm") {
      return "check the plan shown, then hold the deadman and press Move (or Cancel)";
    }
    if (s.waiting_for === "resume") {
      return "the motion stopped: Recover if asked, then Resume (the plan is shown again) or End";
    }
    return s.phase || "…";
  }

  const shown = {};
  function put(id, text) {
    // write a text only when it changed: every write invalidates the layout, and the panel is
    // refreshed with every streamed state (100 per second during a replay)
    const value = String(text);
    if (shown[id] === value) return;
    const el = $(id);
    if (!el) return;
    shown[id] = value;
    el.textContent = value;
  }

  function updatePanel() {
    const s = state.status || {};
    const el = $("status");
    put("status", statusText(s));
    el.dataset.phase = s.phase || "";
    el.dataset.waiting = s.waiting_for || "";
    put("skill", s.skill || "–");
    put("samples", s.n_samples === undefined || s.n_samples === null ? "–" : s.n_samples);
    put("iteration", s.iteration === undefined ? "–" : s.iteration);
    const score = s.score || {};
    if ($("mse")) put("mse", fmt(s.mse));
    if ($("distance")) {
      put("distance", score.distance === undefined || score.distance === null ? "–"
        : (100 * score.distance).toFixed(1) + " cm" + (score.success ? " ✓ reached" : ""));
    }
    const novelty = s.novelty !== null && s.novelty !== undefined ? s.novelty
      : state.preview ? state.preview.novelty : null;
    put("novelty", fmt(novelty, 2));
    put("snapshots", s.n_snapshots === undefined ? "–" : s.n_snapshots);
    const mine = state.role === "controller";
    const idle = s.phase === "idle";
    $("run").disabled = !(mine && idle && (s.waiting_for === "context" || s.waiting_for === "decision"));
    $("accept").disabled = !(mine && idle && s.waiting_for === "decision");
    $("undo").disabled = !(mine && idle && s.waiting_for === "context" && s.can_undo);
    if ($("discard")) $("discard").disabled = !(mine && idle && s.waiting_for === "decision");
    $("random").disabled = !(mine && s.waiting_for === "context");
    $("context").disabled = !(mine && s.waiting_for === "context");
    const role = $("role");
    put("role", state.role === "viewer"
      ? "Read-only view: another browser is teaching this skill. You see what happens but cannot act."
      : state.role === "controller" ? "" : state.role);
    role.hidden = state.role === "controller";
    role.dataset.role = state.role;
    const last = stats.replays[stats.replays.length - 1];
    put("stats", last
      ? `last replay: ${fmt(last.rate_hz, 1)} states/s` +
        (last.input_latency_ms.length
          ? `, input→state ${fmt(median(last.input_latency_ms), 1)} ms (median of ${last.input_latency_ms.length})`
          : "")
      : "");
    const err = state.errors[state.errors.length - 1];
    put("error", err ? err : "");
    if ($("note")) put("note", state.note || "");
    updateOffer(mine && idle && s.waiting_for === "context");
  }

  // -- a refused accept (the skill changed while it was taught): merge it, or keep it aside --
  // The server sends merge_offer after the refusal; Merge does what `incremp skills accept NAME
  // --demo ID` does (a merge snapshot onto the current head), Keep aside leaves it in the store.
  function buildOffer() {
    const err = $("error");
    if ($("offer") || !err) return;
    const box = document.createElement("div");
    box.id = "offer";
    box.className = "offer";
    box.hidden = true;
    box.setAttribute("role", "group");
    box.setAttribute("aria-labelledby", "offer-text");
    box.setAttribute("data-testid", "offer");
    box.innerHTML = '<p id="offer-text" data-testid="offer-text"></p><div class="row buttons">' +
      '<button id="merge" data-testid="merge" title="add it to the current model (M)">' +
      "Merge into the current model</button>" +
      '<button id="keep" data-testid="keep" title="leave it in the store, not in the model (K)">' +
      "Keep aside</button></div>";
    const status = $("status") || err; // right under the status line, next to the buttons
    status.parentNode.insertBefore(box, status.nextSibling);
    if (!$("note")) { // what was merged or kept is said here (the arm's page has this line)
      const note = document.createElement("p");
      note.id = "note";
      note.className = "stats";
      note.setAttribute("data-testid", "note");
      err.parentNode.insertBefore(note, err);
    }
    $("merge").addEventListener("click", () => command({ type: "merge" }));
    $("keep").addEventListener("click", () => command({ type: "keep" }));
  }

  function updateOffer(canAct) {
    const box = $("offer");
    if (!box) return;
    const offer = state.offer;
    box.hidden = !offer;
    if (offer) {
      const n = offer.iterations;
      put("offer-text", `Demonstration ${offer.demonstration} (${n} iteration${n === 1 ? "" : "s"}) ` +
        "is kept in the store but not in the model. Merge it into the current model (snapshot " +
        `${offer.head}), as '${offer.command}' does, or keep it aside.`);
    }
    $("merge").disabled = !(canAct && offer);
    $("keep").disabled = !(canAct && offer);
  }

  function median(a) {
    const b = [...a].sort((x, y) => x - y);
    return b.length ? b[Math.floor(b.length / 2)] : NaN;
  }

  function finishReplayStats() {
    const t = stats.stepTimes;
    if (t.length < 2) return;
    const rate = (t.length - 1) / ((t[t.length - 1] - t[0]) / 1000);
    stats.replays.push({ steps: t.length, rate_hz: rate, input_latency_ms: stats.currentLatency || [] });
    stats.stepTimes = [];
    stats.currentLatency = [];
  }

  function onStep(m) {
    const live = state.live;
    if (m.phase !== live.phase || m.k === 0) {
      if (live.phase === "replaying" && m.phase !== "replaying") finishReplayStats();
      live.phase = m.phase;
      live.frames = [];
      if (m.phase === "replaying") {
        stats.stepTimes = [];
        stats.currentLatency = [];
      }
    }
    live.frames.push(m);
    if (m.phase === "replaying") {
      const now = performance.now();
      stats.stepTimes.push(now);
      for (const [id, sent] of stats.pending) {
        if (id <= m.ack) {
          const ms = now - sent;
          stats.inputLatency.push(ms);
          stats.currentLatency.push(ms);
          stats.pending.delete(id);
        }
      }
    }
    redraw();
  }

  function onMessage(event) {
    let m;
    try {
      m = JSON.parse(event.data);
    } catch (e) {
      return;
    }
    if (window.incrempPanel) window.incrempPanel.onMessage(m); // robot_panel.js (franka / fr3-sim)
    switch (m.type) {
      case "welcome":
        state.scene = m.scene;
        state.role = m.role;
        state.status = m.state.status;
        state.latest = m.state.latest || {};
        state.prior = m.state.prior || null;
        state.offer = state.latest.merge_offer || null;
        if (window.incrempScene && !state.sceneReady) {
          window.incrempScene.init($("canvas"), state, { send, sendInput });
          state.sceneReady = true;
        }
        if (state.latest.context && !$("context").value) {
          $("context").value = state.latest.context.context.map((v) => v.toFixed(2)).join(", ");
        }
        break;
      case "status":
        if (state.status.phase === "replaying" && m.phase !== "replaying") finishReplayStats();
        state.status = m;
        if (m.phase === "idle") state.live.phase = "idle";
        break;
      case "role":
        state.role = m.role;
        break;
      case "step":
        onStep(m);
        return;
      case "context":
        state.latest = { context: m };
        state.offer = null; // a new context: the refused demonstration stays aside
        state.preview = null;
        state.live.frames = [];
        $("context").value = m.context.map((v) => v.toFixed(2)).join(", ");
        break;
      case "tracked":
        state.latest.tracked = m;
        break;
      case "iteration":
        state.latest.iteration = m;
        // eq. 1 put tau_D past a joint limit and it was kept inside: say so (not an error)
        state.note = m.limits
          ? Object.values(m.limits).map((p) => p && p.text).filter(Boolean).join("; ") : "";
        break;
      case "update":
        state.latest.update = m;
        state.prior = m.prior;
        if (m.stopped_by === "max_iterations") {
          state.errors.push(`the limit of ${m.max_iterations} refinement iterations was reached: ` +
            "the last τ_D was accepted (Undo takes it back)");
        }
        break;
      case "undo":
        state.latest = {};
        state.prior = m.prior;
        state.preview = null;
        break;
      case "merge_offer":
        state.offer = m;
        break;
      case "merged": // the refused demonstration is in the model now (a merge snapshot)
        state.offer = null;
        state.latest = {};
        state.prior = m.prior;
        state.preview = null;
        state.note = `demonstration ${m.demonstration} merged into the model: snapshot ${m.snapshot}`;
        break;
      case "kept":
        state.offer = null;
        state.note = `demonstration ${m.demonstration} kept aside in the store (add it later ` +
          `with: ${m.command})`;
        break;
      case "discarded": // the context starts again from the model's guess ("context" follows)
        state.latest = {};
        state.live.frames = [];
        break;
      case "preview":
        state.preview = m;
        if (m.random) $("context").value = m.context.map((v) => v.toFixed(2)).join(", ");
        break;
      case "pong":
        stats.pingMs.push(performance.now() - m.t);
        return;
      case "error":
        state.errors.push(m.message);
        if (state.errors.length > 20) state.errors.shift();
        break;
      default:
        break;
    }
    // the panel (buttons, counters, status line) follows every message at once, so that it
    // never shows an older status than state.status; the canvas is redrawn at the next frame
    updatePanel();
    redraw();
  }

  function connect() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    ws = new WebSocket(`${proto}//${location.host}/ws`);
    ws.onopen = () => {
      state.connected = true;
      reconnectDelay = 250;
      redraw();
    };
    ws.onmessage = onMessage;
    ws.onclose = () => {
      state.connected = false;
      state.role = "connecting";
      redraw();
      setTimeout(connect, reconnectDelay);
      reconnectDelay = Math.min(4000, reconnectDelay * 2);
    };
  }

  // -- controls ----------------------------------------------------------------------------
  function wireControls() {
    $("run").addEventListener("click", () => {
      const s = state.status || {};
      if (s.waiting_for === "context") {
        const c = parseContext();
        if (!c) {
          const n = state.scene ? state.scene.context_names.join(", ") : "numbers";
          state.errors.push(`type the context as ${n} (comma separated)`);
          redraw();
          return;
        }
        command({ type: "run", context: c });
      } else {
        command({ type: "run" });
      }
    });
    $("accept").addEventListener("click", () => {
      // accepting an iteration that fails the task's success test asks first
      const score = (state.status || {}).score || {};
      if (score.success === false) {
        const how = score.distance !== undefined && score.distance !== null
          ? ` (closest approach ${(100 * score.distance).toFixed(1)} cm)` : "";
        if (!window.confirm(`The last run did not reach the target${how}. Accept it anyway?`)) return;
      }
      command({ type: "accept" });
    });
    $("undo").addEventListener("click", () => command({ type: "undo" }));
    // discard: teach this context again from the model's guess; nothing is committed
    if ($("discard")) $("discard").addEventListener("click", () => command({ type: "discard" }));
    $("random").addEventListener("click", () => command({ type: "random" }));
    let previewTimer = null;
    $("context").addEventListener("input", () => {
      clearTimeout(previewTimer);
      previewTimer = setTimeout(() => {
        const c = parseContext();
        if (c) send({ type: "preview", context: c });
      }, 150);
    });
    $("context").addEventListener("keydown", (e) => {
      if (e.key === "Enter" && !$("run").disabled) $("run").click();
    });
  }

  function wireKeys() {
    const keys = new Set(["ArrowUp", "ArrowDown"]);
    window.addEventListener("keydown", (e) => {
      // Enter runs (so a hand can stay on the mouse); a focused button handles Enter itself;
      // A accepts, U undoes, D discards (in-page keys: no global key hooks)
      const el = document.activeElement;
      const typing = el === $("context");
      if (!typing && !e.repeat && (e.key === "a" || e.key === "A") && !$("accept").disabled) {
        $("accept").click();
        return;
      }
      if (!typing && !e.repeat && (e.key === "u" || e.key === "U") && !$("undo").disabled) {
        $("undo").click();
        return;
      }
      if (!typing && !e.repeat && (e.key === "d" || e.key === "D") && $("discard") &&
          !$("discard").disabled) {
        $("discard").click();
        return;
      }
      // M merges a refused accept into the current model, K keeps it aside
      for (const [key, id] of [["m", "merge"], ["k", "keep"]]) {
        if (!typing && !e.repeat && e.key.toLowerCase() === key && $(id) && !$(id).disabled) {
          $(id).click();
          return;
        }
      }
      if (e.key === "Enter" && !e.repeat && el !== $("context") && !(el && el.tagName === "BUTTON")) {
        if (!$("run").disabled) $("run").click();
        return;
      }
      if (!keys.has(e.key)) return;
      if (document.activeElement === $("context")) return; // typing a context
      e.preventDefault();
      if (e.repeat || state.input.keys.has(e.key)) return; // a held key is one input
      state.input.keys.add(e.key);
      sendInput({ type: "key", key: e.key, down: true });
      redraw();
    });
    window.addEventListener("keyup", (e) => {
      if (!keys.has(e.key)) return;
      e.preventDefault();
      if (!state.input.keys.has(e.key)) return;
      state.input.keys.delete(e.key);
      sendInput({ type: "key", key: e.key, down: false });
      redraw();
    });
    window.addEventListener("blur", () => {
      for (const key of state.input.keys) sendInput({ type: "key", key, down: false });
      state.input.keys.clear();
      redraw();
    });
  }

  window.incremp = { state, stats, send, sendInput, command, redraw, latestRuns };
  window.addEventListener("DOMContentLoaded", () => {
    buildOffer();
    wireControls();
    wireKeys();
    connect();
    window.addEventListener("resize", redraw);
  });
})();
