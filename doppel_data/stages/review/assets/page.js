const OPPOSITE = JSON.parse(document.getElementById("opposite").textContent);
let items = [], decided = {}, at = 0;
const q = s => encodeURIComponent(s);
function el(tag, attrs, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}
function thumb(it, id, h, cls, caption) {
  const t = el("div", {class: "tile " + (cls || "")});
  t.appendChild(el("img", {src: "/thumb?scene=" + q(it.scene) + "&image=" + q(id) + "&h=" + h,
    height: h, loading: "lazy", alt: id}));
  t.appendChild(el("div", {}, caption));
  return t;
}
function button(id, label, keyName, action) {
  const b = el("button", {id: id});
  b.appendChild(el("kbd", {}, keyName));
  b.appendChild(document.createTextNode(" " + label));
  b.onclick = action;
  return b;
}
function render() {
  const done = items.filter(it => decided[it.key]).length;
  document.getElementById("counter").textContent =
    done + " decided / " + (items.length - done) + " left";
  const box = document.getElementById("item"), bar = document.getElementById("buttons");
  box.replaceChildren(); bar.replaceChildren();
  const it = items[at];
  if (!it) { box.textContent = "Nothing to review."; return; }
  document.getElementById("where").textContent =
    (at + 1) + " of " + items.length + " - " + it.scene + " - " +
    (it.kind === "image" ? "flagged image" : it.why);
  const d = decided[it.key];
  document.getElementById("decision").textContent = d ?
    "decided: " + d.decision + (d.direction ? " to " + d.direction : "") : "";
  if (it.kind === "image") {
    if (it.reason) box.appendChild(el("p", {id: "reason"}, it.reason));
    box.appendChild(thumb(it, it.image_id, 320, "main", it.note || "filed as " + it.direction));
    for (const n of it.neighbours)
      box.appendChild(thumb(it, n.image_id, 160, "", n.direction + ", " +
        (n.n_inliers === null ? "?" : n.n_inliers) + " matches"));
    bar.appendChild(button("btn-keep", "keep " + it.direction, "k", () => decide("keep")));
    const other = OPPOSITE[it.direction];
    if (other) bar.appendChild(button("btn-opposite", "move to " + other, "o",
      () => decide("move", other)));
    it.directions.forEach((dir, k) => bar.appendChild(button("btn-move-" + dir,
      "move to " + dir, String(k + 1), () => decide("move", dir))));
    bar.appendChild(button("btn-drop", "drop the image", "x", () => decide("drop")));
  } else {
    const t = el("div", {class: "tile"});
    t.appendChild(el("img", {src: "/pair?scene=" + q(it.scene) + "&a=" + q(it.image_a) +
      "&b=" + q(it.image_b) + "&h=260", height: 260, alt: "pair"}));
    t.appendChild(el("div", {}, (it.label === 1 ? "positive" : it.label === 0 ? "negative" :
      "pair") + ", " + it.n_inliers + " verified matches" + where(it)));
    box.appendChild(t);
    bar.appendChild(button("btn-correct", "label correct", "c", () => decide("correct")));
    bar.appendChild(button("btn-wrong", "label wrong", "w", () => decide("wrong")));
    bar.appendChild(button("btn-drop", "drop the pair", "x", () => decide("drop")));
  }
}
function where(it) {
  // where the inliers fall (drawn on the photos): mine-pairs' pair evidence, when it has it
  const pct = (v) => Math.round(100 * v) + "%";
  let text = "";
  if (it.coverage !== null && it.coverage !== undefined)
    text += "; inliers in " + pct(it.coverage) + " of the shared view";
  if (it.conflict !== null && it.conflict !== undefined)
    text += "; " + pct(it.conflict) + " of what both see unmatched";
  return text;
}
function body(it, extra) {
  const b = {scene: it.scene, kind: it.kind, image_id: it.image_id, image_a: it.image_a,
    image_b: it.image_b};
  return JSON.stringify(Object.assign(b, extra || {}));
}
async function post(route, payload) {
  const r = await fetch(route, {method: "POST", body: payload,
    headers: {"Content-Type": "application/json"}});
  const j = await r.json();
  if (!r.ok) { alert(j.error); return false; }
  decided = j.decisions;
  return true;
}
async function decide(decision, direction) {
  const it = items[at];
  if (!it || busy) return;
  busy = true;
  try {
    if (await post("/api/decide", body(it, {decision: decision, direction: direction || null})))
      at = nextUndecided(at);
  } finally { busy = false; }
  render();
}
async function undo() {
  const it = items[at];
  if (!it || !decided[it.key] || busy) return;
  busy = true;
  try { await post("/api/undo", body(it)); } finally { busy = false; }
  render();
}
let busy = false;
function nextUndecided(from) {
  for (let k = from + 1; k < items.length; k++) if (!decided[items[k].key]) return k;
  return Math.min(from + 1, items.length - 1);
}
function go(step) { at = Math.max(0, Math.min(items.length - 1, at + step)); render(); }
document.addEventListener("keydown", e => {
  if (e.ctrlKey || e.metaKey || e.altKey) return;
  const it = items[at], k = e.key;
  if (k === "n" || k === "ArrowRight") go(1);
  else if (k === "p" || k === "ArrowLeft") go(-1);
  else if (k === "u") undo();
  else if (!it) return;
  else if (k === "x") decide("drop");
  else if (it.kind === "image" && k === "k") decide("keep");
  else if (it.kind === "image" && k === "o" && OPPOSITE[it.direction])
    decide("move", OPPOSITE[it.direction]);
  else if (it.kind === "image" && /^[1-9]$/.test(k) && it.directions[Number(k) - 1])
    decide("move", it.directions[Number(k) - 1]);
  else if (it.kind === "pair" && k === "c") decide("correct");
  else if (it.kind === "pair" && k === "w") decide("wrong");
});
fetch("/api/items").then(r => r.json()).then(j => {
  items = j.items; decided = j.decisions;
  const first = items.findIndex(it => !decided[it.key]);
  at = first < 0 ? 0 : first;
  render();
});
