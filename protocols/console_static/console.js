// The targo operator console: polls the run's state, draws the step it waits on, sends one answer per step.
// Plain script, no libraries: the page must work with no internet.
"use strict";

const token = new URLSearchParams(location.search).get("token") || "";
let client = sessionStorage.getItem("targo-client");
if (!client) {
  const bytes = new Uint8Array(16);
  crypto.getRandomValues(bytes);
  client = Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
  sessionStorage.setItem("targo-client", client); // a reload keeps it: the page resumes as itself
}
let shown = null; // "id/role" of the step on screen
let shownId = null; // the id of the step on screen (null: none)
let role = "";

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "text") e.textContent = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

function showError(text) {
  const e = document.getElementById("error");
  e.textContent = text || "";
  e.hidden = !text;
}

async function send(step, answer) {
  showError("");
  for (const b of document.querySelectorAll("#step button")) b.disabled = true;
  const r = await fetch("/api/answer", {
    method: "POST",
    headers: { "Content-Type": "application/json", "X-Targo-Token": token },
    body: JSON.stringify({ client, step: step.id, answer }),
  });
  if (!r.ok) {
    const doc = await r.json().catch(() => ({ error: r.statusText }));
    showError(doc.error);
    for (const b of document.querySelectorAll("#step button")) b.disabled = role !== "controller";
    return;
  }
  // the next step (a mask, the grasp) follows within a second: look for it often until it is there
  for (let i = 0; i < 80 && (shownId === null || shownId === step.id); i++) {
    await new Promise((done) => setTimeout(done, 50));
    await poll();
  }
}

function button(text, cls, onclick, choice) {
  const b = el("button", { class: cls, "data-choice": choice || text, onclick }, text);
  b.disabled = role !== "controller";
  return b;
}

function imageOf(step) {
  return el("img", { id: "frame", src: `/api/image/${step.id}?token=${encodeURIComponent(token)}`, alt: "frame" });
}

function levelText(level) {
  return level ? `${level[0].toFixed(1)}-${level[1].toFixed(1)}` : "any";
}

function drawSetup(box, step) {
  const info = step.info;
  box.append(el("p", { text: info.text }));
  const list = el("div", { class: "objects" });
  for (const name of info.objects) {
    list.append(el("label", {}, el("input", { type: "checkbox", value: name, name: "object" }), " " + name));
  }
  const other = el("input", { type: "text", id: "other-objects", placeholder: "other objects, comma-separated" });
  const target = el("input", { type: "text", id: "target", placeholder: "the target's name" });
  box.append(list, el("p", {}, other), el("p", {}, "Target: ", target));
  box.append(
    button("Done", "go", () => {
      const names = Array.from(document.querySelectorAll("input[name=object]:checked"), (c) => c.value);
      for (const n of other.value.split(",")) if (n.trim()) names.push(n.trim());
      send(step, { objects: names, target: target.value });
    }, "done"),
  );
}

function drawPrompt(box, step) {
  box.append(el("p", { text: step.info.text }));
  const frame = el("div", { class: "frame", id: "prompt-frame" });
  const img = imageOf(step);
  img.draggable = false;
  frame.append(img);
  let start = null;
  const at = (ev) => {
    const r = img.getBoundingClientRect();
    const sx = step.info.width / r.width, sy = step.info.height / r.height;
    return [
      Math.min(step.info.width - 1, Math.max(0, Math.round((ev.clientX - r.left) * sx))),
      Math.min(step.info.height - 1, Math.max(0, Math.round((ev.clientY - r.top) * sy))),
    ];
  };
  frame.addEventListener("mousedown", (ev) => { if (role === "controller") start = at(ev); });
  frame.addEventListener("mouseup", (ev) => {
    if (!start || role !== "controller") return;
    const end = at(ev);
    const p = start;
    start = null;
    if (Math.abs(end[0] - p[0]) < 4 && Math.abs(end[1] - p[1]) < 4) send(step, { point: p });
    else send(step, { box: [Math.min(p[0], end[0]), Math.min(p[1], end[1]), Math.max(p[0], end[0]), Math.max(p[1], end[1])] });
  });
  box.append(frame);
  if (step.info.sim_click) {
    const [x, y] = step.info.sim_click;
    box.append(el("p", { id: "sim-click", "data-x": x, "data-y": y, text: `The simulator's operator would click (${x}, ${y}).` }));
  }
}

function drawMask(box, step) {
  const i = step.info;
  const where = i.inside_level ? "inside" : "OUTSIDE";
  box.append(el("div", { class: "frame" }, imageOf(step)));
  box.append(el("p", { id: "mask-info", text: `mask: ${i.pixels} px, score ${i.score.toFixed(2)}; estimated OL ${i.occlusion_estimate.toFixed(2)}, ${where} the level ${levelText(i.level)}` }));
  if (!i.inside_level) box.append(el("p", { class: "warn", text: "Accept records the trial flagged as outside its level." }));
  box.append(
    button("Accept", "go", () => send(step, { choice: "accept" }), "accept"),
    button("Prompt again", "", () => send(step, { choice: "reprompt" }), "reprompt"),
    button("Rearrange", "", () => send(step, { choice: "rearrange" }), "rearrange"),
  );
}

function drawGo(box, step) {
  const i = step.info;
  box.append(el("div", { class: "frame" }, imageOf(step)));
  const lines = el("ul", { id: "grasp-info" });
  for (const l of i.lines) lines.append(el("li", { text: l }));
  box.append(el("p", { text: "The hand at the chosen grasp (open in orange, at the grasp's width in red). Nothing moves until Go." }), lines);
  box.append(
    button("Go", "go", () => send(step, { choice: "go" }), "go"),
    button("Stop", "stop", () => send(step, { choice: "stop" }), "stop"),
  );
}

function drawJudge(box, step) {
  const i = step.info;
  const detected = i.object_detected === null ? "unknown" : i.object_detected ? "yes" : "no";
  box.append(el("p", { text: i.text }));
  box.append(el("p", { id: "object-detected", text: `The gripper detects an object: ${detected}` + (i.width !== null ? ` (width ${(100 * i.width).toFixed(1)} cm)` : "") }));
  const reason = el("select", { id: "reason" });
  for (const r of i.reasons) reason.append(el("option", { value: r }, r));
  box.append(
    button("Success", "go", () => send(step, { choice: "success" }), "success"),
    el("p", {}, button("Failure", "stop", () => send(step, { choice: "failure", reason: reason.value }), "failure"), " because ", reason),
  );
}

const DRAW = { setup: drawSetup, prompt: drawPrompt, mask: drawMask, go: drawGo, judge: drawJudge };

function drawSummary(s) {
  const box = document.getElementById("summary");
  box.replaceChildren();
  if (!s || !s.levels) return;
  const t = el("table", { id: "levels" }, el("tr", {}, el("th", { text: "level" }), el("th", { text: "trials" }), el("th", { text: "needed" }), el("th", { text: "success (95% interval)" })));
  for (const l of s.levels) {
    const ci = l.ci95 ? ` (${Math.round(100 * l.ci95[0])}-${Math.round(100 * l.ci95[1])}%)` : "";
    t.append(el("tr", {}, el("td", { text: l.level }), el("td", { text: String(l.trials) }), el("td", { text: String(l.needed) }), el("td", { text: l.trials ? `${l.successes}/${l.trials}${ci}` : "-" })));
  }
  box.append(t, el("h2", { text: "Trials" }));
  const list = el("ul", { id: "trials" });
  for (const r of s.trials || []) {
    const item = el("li", {}, `${r.trial_id} ${r.level || ""} ${r.target}: ${r.outcome}${r.failure_reason ? " (" + r.failure_reason + ")" : ""}`);
    if (r.recording_path) {
      item.append(" ", el("button", { class: "open", "data-trial": r.trial_id, onclick: () => openViewer(r.trial_id) }, "open in the web viewer"));
    }
    if (r.web_viewer) item.append(" ", el("code", { text: r.web_viewer }));
    if (r.viewer) item.append(" or ", el("code", { text: r.viewer }));
    list.append(item);
  }
  box.append(list);
}

async function openViewer(trial) {
  showError("");
  const r = await fetch("/api/view", {
    method: "POST",
    headers: { "Content-Type": "application/json", "X-Targo-Token": token },
    body: JSON.stringify({ trial }),
  });
  const doc = await r.json().catch(() => ({ error: r.statusText }));
  if (!r.ok) { showError(doc.error); return; }
  const link = document.getElementById("viewer-link");
  link.href = doc.url;
  link.textContent = `the recording of ${trial} in rerun's web viewer`;
  link.hidden = false;
  window.open(doc.url, "_blank", "noopener");
}

let summaryKey = "";

async function poll() {
  try {
    const r = await fetch(`/api/state?client=${client}`, { headers: { "X-Targo-Token": token } });
    const s = await r.json();
    if (!r.ok) { showError(s.error); return; }
    role = s.role;
    const badge = document.getElementById("role");
    badge.textContent = role === "controller" ? "you answer" : "read-only: another page is answering";
    badge.className = "role " + role;
    document.getElementById("message").textContent = s.closed ? "the run has ended" : s.message;
    const key = JSON.stringify(s.summary);
    if (key !== summaryKey) { summaryKey = key; drawSummary(s.summary); }
    const box = document.getElementById("step");
    const stepKey = s.step ? `${s.step.id}/${role}` : `none/${role}`;
    if (stepKey !== shown) {
      shown = stepKey;
      box.replaceChildren();
      shownId = s.step ? s.step.id : null;
      box.dataset.kind = s.step ? s.step.kind : "";
      box.dataset.step = s.step ? String(s.step.id) : "";
      if (s.step) DRAW[s.step.kind](box, s.step);
      else box.append(el("p", { text: s.closed ? "The run has ended." : "Waiting for the cell..." }));
    }
  } catch (e) {
    showError("the run does not answer: waiting for it"); // a dropped connection never answers for anyone
  }
}

setInterval(poll, 500);
poll();
