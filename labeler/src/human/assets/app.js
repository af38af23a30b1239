// The labeling page: two clips drawn from JPEG frame strips into two canvases by one
// requestAnimationFrame clock (both show frame floor(t * fps) mod frames: in step by
// construction), a z slider, buttons and keys; every answer is confirmed only once the
// labeler has committed it.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  function newSession() {
    const b = new Uint8Array(16);
    crypto.getRandomValues(b);
    return Array.from(b, (x) => x.toString(16).padStart(2, "0")).join("");
  }
  // sessionStorage: a reload keeps the tab's session (and its open pair); another tab gets a new one.
  let session = sessionStorage.getItem("rlhps-session");
  if (!session) { session = newSession(); sessionStorage.setItem("rlhps-session", session); }

  // localStorage: the person's name is asked once per browser, every tab labels under it.
  const nameInput = $("name");
  nameInput.value = localStorage.getItem("rlhps-name") || "";
  nameInput.addEventListener("change", () => {
    nameInput.value = nameInput.value.trim();
    localStorage.setItem("rlhps-name", nameInput.value);
  });
  function personName() { return nameInput.value.trim(); }

  const state = {
    pair: null, left: null, right: null, frames: 0, fps: 25, seconds: 0,
    speed: 1, t0: performance.now(), clockBase: 0, framesDrawn: 0, lastIndex: -1, busy: false,
  };
  window.rlhps = { state, session, post, loadPair };

  function showError(msg) { const e = $("error"); e.textContent = msg; e.hidden = false; }
  function clearError() { const e = $("error"); e.textContent = ""; e.hidden = true; }
  function status(msg) { $("status").textContent = msg; }
  // The last answer's fate stays shown while the next pair loads.
  function saved(msg) { $("saved").textContent = msg; }

  function fmtDuration(secs) {
    const s = Math.max(0, Math.round(Number(secs)));
    if (s < 60) return `${s} s`;
    const m = Math.round(s / 60);
    return m < 60 ? `${m} min` : `${Math.floor(m / 60)} h ${m % 60} min`;
  }
  function fmtProgress(p) {
    if (!p) return "";
    const acc = (p.val_accuracy === null || p.val_accuracy === undefined)
      ? "n/a (no weights yet)" : Number(p.val_accuracy).toFixed(3);
    const waiting = p.agent_waiting
      ? ` · the agent is waiting for you: ${p.labels} of ${p.due} due` : "";
    const left = (p.eta_secs === null || p.eta_secs === undefined) ? ""
      : ` · about ${fmtDuration(p.eta_secs)} of labelling left at your pace (${Number(p.secs_per_label).toFixed(1)} s a label)`;
    const who = personName();
    const mine = who && p.people ? ` · yours (${who}): ${p.people["human:" + who.replace(/ /g, "_")] || 0}` : "";
    const a = p.agreement;
    const agree = a ? ` · agreement on ${a.pairs} pairs shown again: ${Math.round(100 * a.same_side)} % same side, mean |dz| ${Number(a.mean_abs_dz).toFixed(2)}` : "";
    return `labels ${p.labels} of ${p.budget} (people: ${p.human_labels})${mine}${agree}${waiting}${left} · agent timestep ${p.agent_step} of ${p.total_timesteps}` +
      ` · predictor validation accuracy ${acc} · pairs ready ahead ${p.ready}`;
  }
  function showProgress(p) { $("progress").textContent = fmtProgress(p); }

  async function getJson(url) {
    const r = await fetch(url, { cache: "no-store" });
    const body = await r.json().catch(() => ({}));
    if (!r.ok) throw new Error(body.error || `HTTP ${r.status}`);
    return body;
  }

  // POSTs `body` (a string) and shows the labeler's message when it refuses.
  async function post(path, body, contentType) {
    const r = await fetch(path, {
      method: "POST", headers: { "Content-Type": contentType || "application/json" }, body,
    });
    const data = await r.json().catch(() => ({ error: `HTTP ${r.status}` }));
    if (!r.ok) { showError(`refused (HTTP ${r.status}): ${data.error}`); }
    return { status: r.status, data };
  }

  async function strip(id, side) {
    const r = await fetch(`api/clip/${id}/${side}`);
    if (!r.ok) throw new Error(`clip ${side}: HTTP ${r.status}`);
    return createImageBitmap(await r.blob());
  }

  let waitTimer = null;
  async function loadPair() {
    clearTimeout(waitTimer);
    try {
      const d = await getJson(`api/pair?session=${session}`);
      showProgress(d.progress);
      if (!d.pair) {
        state.pair = null;
        const p = d.progress || {};
        status(p.labels >= p.budget
          ? "the label budget is used up: thank you"
          : `rendering the next pair (waiting for the agent's clips that lie inside one episode; ${p.skipped_across_reset || 0} crossed a reset and are not shown)…`);
        waitTimer = setTimeout(loadPair, 500);
        return;
      }
      if (state.pair && state.pair.id === d.pair.id && state.left) return;
      const [left, right] = await Promise.all([strip(d.pair.id, "left"), strip(d.pair.id, "right")]);
      for (const c of [$("left"), $("right")]) { c.width = d.width; c.height = d.height; }
      Object.assign(state, {
        pair: d.pair, left, right, w: d.width, h: d.height,
        frames: Math.min(d.pair.left.frames, d.pair.right.frames),
        fps: d.pair.left.fps, seconds: d.pair.left.seconds,
        t0: performance.now(), clockBase: 0, lastIndex: -1,
      });
      $("z").value = "0.5"; showZ();
      showPlayback();
      status(`pair ${d.pair.id}`);
    } catch (e) {
      showError(String(e.message || e));
      waitTimer = setTimeout(loadPair, 2000);
    }
  }

  function showPlayback() {
    if (!state.pair) return;
    const plays = state.seconds / state.speed;
    $("playback").textContent =
      `playback ${state.speed.toFixed(2)}× real time: ${state.seconds.toFixed(2)} s of robot time shown in ` +
      `${plays.toFixed(2)} s, ${(state.fps * state.speed).toFixed(1)} frames/s, looping (${state.frames} frames a clip)`;
    for (const b of document.querySelectorAll("#speeds button")) {
      b.classList.toggle("on", Number(b.dataset.speed) === state.speed);
    }
  }

  function setSpeed(speed) {
    // Keep the clip where it is: restart the clock from the current clip time.
    const now = performance.now();
    state.clockBase += ((now - state.t0) / 1000) * state.speed;
    state.t0 = now;
    state.speed = speed;
    showPlayback();
  }

  function draw(now) {
    if (state.pair && state.left && state.right && state.frames > 0) {
      const t = state.clockBase + ((now - state.t0) / 1000) * state.speed;
      const i = Math.floor(t * state.fps) % state.frames;
      if (i !== state.lastIndex) {
        for (const [canvas, img] of [[$("left"), state.left], [$("right"), state.right]]) {
          canvas.getContext("2d").drawImage(img, 0, i * state.h, state.w, state.h, 0, 0, state.w, state.h);
        }
        state.lastIndex = i;
        state.framesDrawn += 1;
      }
    }
    requestAnimationFrame(draw);
  }

  function showZ() { $("zval").textContent = Number($("z").value).toFixed(2); }

  async function answer(z) {
    if (!state.pair || state.busy) return;
    state.busy = true;
    clearError();
    try {
      const body = { session, pair: state.pair.id, z };
      if (personName()) body.name = personName();
      const r = await post("api/answer", JSON.stringify(body));
      if (r.status === 200) {
        saved(`saved: z = ${Number(z).toFixed(2)} for pair ${state.pair.id}`);
        showProgress(r.data.progress);
        state.pair = null; state.left = null;
        await loadPair();
      } else if (r.status === 404) {
        state.pair = null; await loadPair();
      }
    } catch (e) {
      showError(`not saved: ${e.message || e} (is the labeler running?)`);
    } finally {
      state.busy = false;
    }
  }

  async function skip() {
    if (!state.pair || state.busy) return;
    state.busy = true;
    clearError();
    try {
      const r = await post("api/skip", JSON.stringify({ session, pair: state.pair.id }));
      if (r.status === 200 || r.status === 404) {
        saved("skipped: the pair goes back, no label");
        state.pair = null; state.left = null;
        await loadPair();
      }
    } finally {
      state.busy = false;
    }
  }

  $("z").addEventListener("input", showZ);
  $("submit").addEventListener("click", () => answer(Number($("z").value)));
  $("btn-left").addEventListener("click", () => answer(1));
  $("btn-equal").addEventListener("click", () => answer(0.5));
  $("btn-right").addEventListener("click", () => answer(0));
  $("btn-skip").addEventListener("click", skip);
  for (const b of document.querySelectorAll("#speeds button")) {
    b.addEventListener("click", () => setSpeed(Number(b.dataset.speed)));
  }
  document.addEventListener("keydown", (e) => {
    if (e.target === nameInput) return; // typing a name answers nothing
    if (e.target && e.target.tagName === "INPUT" && (e.key === "ArrowLeft" || e.key === "ArrowRight")) return;
    if (e.key === "1" || e.key === "ArrowLeft") answer(1);
    else if (e.key === "2" || e.key === "ArrowDown") answer(0.5);
    else if (e.key === "3" || e.key === "ArrowRight") answer(0);
    else if (e.key === "Enter") answer(Number($("z").value));
    else if (e.key === "c") skip();
  });
  setInterval(async () => {
    try { showProgress(await getJson(`api/progress?session=${session}`)); } catch (_) { /* shown on the next answer */ }
  }, 2000);
  loadPair();
  requestAnimationFrame(draw);
})();
