// The review app of `impress review LIBRARY_DIR --serve`: variants played in step, notes, statuses and
// ratings. One clock for every player: the time t (seconds, the motion's own) runs from the wall clock
// times the speed; each player shows its frame floor(t * fps), so every player is on the frame of the
// same instant and a sequence of N frames at fps plays for N / fps seconds. The scrubber is in frames
// of the first selected variant's rate; the timeline is as long as the longest selected sequence, and
// with loop on, shorter ones loop within it. Every frame is preloaded before it is drawn (a canvas
// per player, drawn at its natural size). A page's writes go out in order, each with an id made here,
// retried with it when an answer is lost, so each lands once. Nothing from the server is inserted as
// HTML (textContent only).
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const state = {
    lib: null, reviews: {}, selected: [], players: [], focus: null, detail: null, detailSeq: 0,
    playing: false, speed: 1, loop: true, t: 0, tStart: 0, wallStart: 0, layout: "ab", ratingsDirty: false,
  };

  class ApiError extends Error {
    constructor(status, message) { super(message); this.status = status; }
  }

  function el(tag, props = {}, ...children) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(props)) {
      if (k === "dataset") Object.assign(node.dataset, v);
      else if (k === "text") node.textContent = v;
      else node[k] = v;
    }
    for (const c of children) node.append(c);
    return node;
  }
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  const mod = (a, n) => ((a % n) + n) % n;
  const pad = (k) => String(k).padStart(4, "0");
  const signed = (w) => (w >= 0 ? "+" : "") + w.toFixed(2);
  const when = (iso) => new Date(iso).toLocaleString();

  function newId() {
    const b = new Uint8Array(16);
    crypto.getRandomValues(b);
    return Array.from(b, (x) => x.toString(16).padStart(2, "0")).join("");
  }

  function banner(text) {
    const b = $("banner");
    b.textContent = text || "";
    b.hidden = !text;
  }

  async function api(method, path, body) {
    const opts = { method, headers: {} };
    if (body !== undefined) {
      opts.headers["Content-Type"] = "application/json";
      opts.body = JSON.stringify(body);
    }
    const tries = method === "GET" ? 1 : 4;
    let last = "";
    for (let attempt = 0; attempt < tries; attempt++) {
      let r;
      try {
        r = await fetch(path, opts);
      } catch (e) {
        last = String(e);
        await sleep(250 * (attempt + 1));
        continue;
      }
      const doc = await r.json().catch(() => ({ error: r.statusText }));
      if (r.status === 503 && attempt + 1 < tries) {
        last = doc.error;
        await sleep(250 * (attempt + 1));
        continue;
      }
      if (!r.ok) throw new ApiError(r.status, doc.error || r.statusText);
      return doc;
    }
    throw new ApiError(0, "the review server did not answer (" + last + ")");
  }

  // A page's writes go out one after the other, in the order they were made, so that the last of two
  // quick saves is the one that stays (pages of other reviewers write beside them at the same time).
  let queue = Promise.resolve();
  function write(method, path, body) {
    const run = () => api(method, path, body);
    const p = queue.then(run, run);
    queue = p.catch(() => undefined);
    return p;
  }

  function reviewer() {
    return $("reviewer").value.trim();
  }

  function needReviewer() {
    if (reviewer()) return true;
    banner("enter your name as reviewer (top right) first");
    $("reviewer").focus();
    return false;
  }

  function label(v) {
    if (!v.kind) return "";  // a blind session: the code only
    if (v.kind === "standard") return "standard";
    if (v.kind === "mix") return v.impressions.map((n, i) => `${n} ${signed(v.weights[i])}`).join(", ");
    return `${v.impressions[0]} w = ${signed(v.weights[0])}`;
  }

  const titled = (v) => (label(v) ? `${v.name} (${label(v)})` : v.name);

  // A blind session shows each rater the variants in an order of their own (counterbalanced: drawn from
  // the rater's name), the same on every visit; otherwise in library order.
  function hash(text) {
    let h = 2166136261;
    for (const c of text) h = Math.imul(h ^ c.codePointAt(0), 16777619) >>> 0;
    return h;
  }

  function ordered() {
    const vs = [...state.lib.variants];
    if (!state.lib.blind) return vs;
    const who = reviewer();
    return vs.map((v) => [hash(who + "/" + v.name), v]).sort((a, b) => a[0] - b[0] || (a[1].name < b[1].name ? -1 : 1))
      .map((x) => x[1]);
  }

  // ---- the variant list ------------------------------------------------------------------------------
  function renderList() {
    const ul = $("variant-list");
    ul.replaceChildren();
    for (const v of ordered()) {
      const r = state.reviews[v.name] || {};
      const status = r.status ? r.status.status : "";
      const rated = Object.values(r.ratings || {}).reduce((n, s) => Math.max(n, s.n), 0);
      const box = el("input", { type: "checkbox", checked: state.selected.includes(v.name),
        disabled: !v.sequence, dataset: { select: v.name }, title: v.sequence ? "play it" : "no frames rendered" });
      box.addEventListener("change", () => toggle(v.name, box.checked));
      const name = el("span", { className: "name", text: v.name, title: label(v), dataset: { focus: v.name } });
      name.addEventListener("click", () => setFocus(v.name));
      const badge = el("span", { className: "badge " + status, text: status || "pending",
        dataset: { status: v.name } });
      const counts = el("span", { className: "facts", text: `${r.notes || 0}n ${rated}r`,
        title: `${r.notes || 0} notes, ${rated} raters` });
      ul.append(el("li", { className: v.name === state.focus ? "focus" : "" }, box, name, badge, counts));
    }
  }

  function toggle(name, on) {
    state.selected = on ? [...state.selected.filter((n) => n !== name), name] : state.selected.filter((n) => n !== name);
    buildPlayers();
    if (on && !state.focus) setFocus(name);
  }

  // ---- players ---------------------------------------------------------------------------------------
  function buildPlayers() {
    const box = $("players");
    const keep = new Map(state.players.map((p) => [p.v.name, p]));
    state.players = [];
    box.replaceChildren();
    for (const name of state.selected) {
      const v = state.lib.variants.find((x) => x.name === name);
      const p = keep.get(name) || makePlayer(v);
      state.players.push(p);
      box.append(p.fig);
    }
    if (!state.players.length) box.append(el("p", { className: "hint", text: "Select variants on the left to play them in step." }));
    box.className = state.layout;
    const tl = timeline();
    $("scrub").max = String(tl.frames - 1);
    if (state.t >= tl.duration) state.t = 0;
    for (const p of state.players) p.shown = -1;
    draw();
  }

  function makePlayer(v) {
    const seq = v.sequence;
    const canvas = el("canvas", { width: 1, height: 1 });
    const count = el("span", { text: "loading" });
    const fig = el("figure", { className: "player", dataset: { variant: v.name, frame: "-1", loaded: "0" } },
      canvas, el("figcaption", {}, el("span", { text: titled(v) }), count));
    const p = { v, seq, fig, canvas, ctx: canvas.getContext("2d"), count, images: [], loaded: 0, shown: -1 };
    fig.addEventListener("click", () => setFocus(v.name));
    for (let k = 0; k < seq.frames; k++) {
      const img = new Image();
      img.onload = () => {
        if (p.loaded === 0 || canvas.width !== img.naturalWidth) {
          canvas.width = img.naturalWidth;
          canvas.height = img.naturalHeight;
          p.shown = -1;
        }
        p.loaded += 1;
        if (p.loaded === seq.frames) fig.dataset.loaded = "1";
        else count.textContent = `loading ${p.loaded} / ${seq.frames}`;
        draw();
      };
      img.onerror = () => banner(`frame ${k} of ${v.name} did not load`);
      img.src = seq.url + "frame_" + pad(k) + ".png";
      p.images.push(img);
    }
    return p;
  }

  function timeline() {
    if (!state.players.length) return { fps: 30, frames: 1, duration: 1 / 30 };
    const fps = state.players[0].seq.fps;
    const duration = Math.max(...state.players.map((p) => p.seq.frames / p.seq.fps));
    return { fps, frames: Math.max(1, Math.round(duration * fps)), duration };
  }

  function frameAt(p, t) {
    const k = Math.floor(t * p.seq.fps + 1e-6);
    return state.loop ? mod(k, p.seq.frames) : Math.min(Math.max(k, 0), p.seq.frames - 1);
  }

  function draw() {
    const tl = timeline();
    for (const p of state.players) {
      const k = frameAt(p, state.t);
      const img = p.images[k];
      if (k !== p.shown && img && img.complete && img.naturalWidth) {
        p.ctx.drawImage(img, 0, 0);
        p.shown = k;
        p.fig.dataset.frame = String(k);
        p.count.textContent = `frame ${k} / ${p.seq.frames} · ${(k / p.seq.fps).toFixed(2)} s`;
      }
    }
    const f = Math.min(Math.floor(state.t * tl.fps + 1e-6), tl.frames - 1);
    const scrub = $("scrub");
    if (scrub.value !== String(f)) scrub.value = String(f);
    const text = `frame ${f} / ${tl.frames} · ${state.t.toFixed(2)} / ${tl.duration.toFixed(2)} s`;
    if ($("counter").textContent !== text) $("counter").textContent = text;
  }

  function tick(now) {
    if (state.playing) {
      const tl = timeline();
      // (a frame's timestamp can precede the click that started playing: never before the start)
      let t = state.tStart + (Math.max(now - state.wallStart, 0) / 1000) * state.speed;
      if (t >= tl.duration) {
        if (state.loop) t = mod(t, tl.duration);
        else {
          t = tl.duration - 0.5 / tl.fps;
          setPlaying(false);
        }
      }
      state.t = t;
    }
    draw();
    requestAnimationFrame(tick);
  }

  function setPlaying(on) {
    state.playing = on && state.players.length > 0;
    state.tStart = state.t;
    state.wallStart = performance.now();
    $("play").textContent = state.playing ? "pause" : "play";
    $("play").classList.toggle("on", state.playing);
  }

  function seekFrame(f) {
    const tl = timeline();
    const frames = tl.frames;
    f = state.loop ? mod(f, frames) : Math.min(Math.max(f, 0), frames - 1);
    state.t = f / tl.fps;
    state.tStart = state.t;
    state.wallStart = performance.now();
    draw();
  }

  function currentFrame(name) {
    const p = state.players.find((x) => x.v.name === name);
    return p ? frameAt(p, state.t) : null;
  }

  // ---- the panel: status, notes, ratings ---------------------------------------------------------------
  function setFocus(name) {
    if (name !== state.focus) state.ratingsDirty = false;
    state.focus = name;
    for (const p of state.players) p.fig.classList.toggle("focus", p.v.name === name);
    renderList();
    loadDetail();
  }

  async function loadDetail() {
    const name = state.focus;
    if (!name) return;
    const seq = ++state.detailSeq;
    try {
      const who = reviewer();
      const d = await api("GET", `/api/variants/${encodeURIComponent(name)}` + (who ? `?rater=${encodeURIComponent(who)}` : ""));
      if (seq !== state.detailSeq || name !== state.focus) return;
      state.detail = d;
      renderPanel();
    } catch (e) {
      banner(e.message);
    }
  }

  async function loadReviews() {
    try {
      const who = reviewer();
      state.reviews = await api("GET", "/api/reviews" + (who ? `?rater=${encodeURIComponent(who)}` : ""));
      renderList();
    } catch (e) {
      banner(e.message);
    }
  }

  function renderPanel() {
    const d = state.detail;
    const v = state.lib.variants.find((x) => x.name === d.variant);
    $("panel").hidden = false;
    $("panel").dataset.variant = d.variant;
    $("panel-title").textContent = label(v) ? `${v.name}: ${label(v)}` : v.name;
    const hz = v.fundamental_hz ? `${v.fundamental_hz.toFixed(3)} Hz` : "";
    const s = v.sequence;
    $("panel-facts").textContent = [v.kind, hz && `fundamental ${hz}`,
      s && `${s.frames} frames at ${s.fps} fps = ${s.duration_s.toFixed(2)} s`, s && s.cycles && `${s.cycles} cycles`,
      s && `camera ${s.camera}`].filter(Boolean).join(" · ");
    const st = d.status;
    $("status-now").textContent = st ? `${st.status} by ${st.author}, ${when(st.created_at)}` : "pending (no status yet)";
    $("status-now").dataset.status = st ? st.status : "pending";
    for (const b of document.querySelectorAll("#status-buttons button")) b.classList.toggle("on", !!st && b.dataset.status === st.status);
    $("status-history").replaceChildren(...d.statuses.slice(0, -1).reverse().map((x) =>
      el("li", { className: x.current ? "" : "old", text: `${x.status} by ${x.author}, ${when(x.created_at)}` })));
    $("notes").replaceChildren(...d.notes.map((n) => {
      const meta = el("div", { className: "meta", text: `${n.author} · ${when(n.created_at)}` + (n.current ? "" : " · an earlier build") });
      if (n.frame !== null && n.frame !== undefined) {
        const at = el("a", { href: "#", text: ` · at frame ${n.frame}` });
        at.addEventListener("click", (e) => { e.preventDefault(); setPlaying(false); seekFrame(n.frame); });
        meta.append(at);
      }
      return el("li", { className: n.current ? "" : "old", dataset: { id: n.id } }, meta, el("div", { className: "body", text: n.body }));
    }));
    const tbody = $("ratings").tBodies[0];
    const unsaved = {};  // choices not saved yet survive a refresh
    if (state.ratingsDirty) {
      for (const r of tbody.querySelectorAll("input:checked")) unsaved[r.name.slice(5)] = Number(r.value);
    }
    tbody.replaceChildren();
    for (const sc of state.lib.scales) {
      const row = el("tr", { dataset: { scale: sc.key } }, el("td", { className: "key", text: sc.key }),
        el("td", { className: "low", text: sc.low }));
      for (let k = 1; k <= sc.points; k++) {
        const chosen = state.ratingsDirty && sc.key in unsaved ? unsaved[sc.key] : d.mine[sc.key];
        const r = el("input", { type: "radio", name: `rate-${sc.key}`, value: String(k), checked: chosen === k,
          title: `${sc.key}: ${k} (1 ${sc.low} … 4 neither … ${sc.points} ${sc.high})` });
        r.addEventListener("change", () => { state.ratingsDirty = true; });
        row.append(el("td", {}, r));
      }
      const sum = d.ratings[sc.key];
      row.append(el("td", { className: "high", text: sc.high }),
        el("td", { className: "mean", text: sum ? `${sum.mean.toFixed(2)} (n ${sum.n})` : "",
          title: sum ? `mean of ${sum.n} raters` + (sum.sd !== null ? `, sd ${sum.sd.toFixed(2)}` : "") : "" }));
      tbody.append(row);
    }
  }

  async function addNote() {
    if (!needReviewer() || !state.focus) return;
    const text = $("note-body").value;
    if (!text.trim()) return;
    const name = state.focus;
    const frame = $("note-at-frame").checked ? currentFrame(name) : null;
    $("note-body").value = "";
    try {
      await write("POST", `/api/variants/${encodeURIComponent(name)}/notes`, { id: newId(), author: reviewer(), body: text, frame });
      banner("");
    } catch (e) {
      $("note-body").value = text;
      banner(e.message);
    }
    await refresh();
  }

  async function setStatus(status) {
    if (!needReviewer() || !state.focus) return;
    try {
      await write("POST", `/api/variants/${encodeURIComponent(state.focus)}/status`, { id: newId(), author: reviewer(), status });
      banner("");
    } catch (e) {
      banner(e.message);
    }
    await refresh();
  }

  async function saveRatings() {
    if (!needReviewer() || !state.focus) return;
    const values = {};
    for (const sc of state.lib.scales) {
      const on = document.querySelector(`input[name="rate-${sc.key}"]:checked`);
      if (on) values[sc.key] = Number(on.value);
      else if (state.detail && state.detail.mine[sc.key] !== undefined) values[sc.key] = null;
    }
    if (!Object.keys(values).length) {
      $("ratings-state").textContent = "choose a point on a scale first";
      return;
    }
    try {
      const r = await write("PUT", `/api/variants/${encodeURIComponent(state.focus)}/ratings`, { rater: reviewer(), values });
      state.ratingsDirty = false;
      $("ratings-state").textContent = `saved ${Object.keys(r.mine).length} ratings`;
      banner("");
    } catch (e) {
      banner(e.message);
    }
    await refresh();
  }

  async function refresh() {
    await Promise.all([loadReviews(), loadDetail()]);
  }

  // ---- start -----------------------------------------------------------------------------------------
  async function start() {
    $("reviewer").value = localStorage.getItem("impress.reviewer") || "";
    $("reviewer").addEventListener("change", () => {
      localStorage.setItem("impress.reviewer", reviewer());
      refresh();
    });
    $("play").addEventListener("click", () => setPlaying(!state.playing));
    $("step-back").addEventListener("click", () => { setPlaying(false); seekFrame(Number($("scrub").value) - 1); });
    $("step-fwd").addEventListener("click", () => { setPlaying(false); seekFrame(Number($("scrub").value) + 1); });
    $("scrub").addEventListener("input", () => { setPlaying(false); seekFrame(Number($("scrub").value)); });
    $("speed").addEventListener("change", () => {
      state.speed = Number($("speed").value);
      setPlaying(state.playing);
    });
    $("loop").addEventListener("change", () => { state.loop = $("loop").checked; setPlaying(state.playing); });
    $("layout-ab").addEventListener("click", () => { state.layout = "ab"; buildPlayers(); });
    $("layout-grid").addEventListener("click", () => { state.layout = "grid"; buildPlayers(); });
    $("clear").addEventListener("click", () => { state.selected = []; buildPlayers(); renderList(); });
    $("add-note").addEventListener("click", addNote);
    $("save-ratings").addEventListener("click", saveRatings);
    for (const b of document.querySelectorAll("#status-buttons button")) b.addEventListener("click", () => setStatus(b.dataset.status));
    document.addEventListener("keydown", (e) => {
      if (e.target.closest("input[type=text], textarea, select")) return;
      if (e.key === " ") { e.preventDefault(); setPlaying(!state.playing); }
      else if (e.key === "ArrowLeft") { setPlaying(false); seekFrame(Number($("scrub").value) - 1); }
      else if (e.key === "ArrowRight") { setPlaying(false); seekFrame(Number($("scrub").value) + 1); }
    });
    try {
      state.lib = await api("GET", "/api/library");
    } catch (e) {
      banner(e.message);
      return;
    }
    document.title = `${state.lib.name} - impress review`;
    $("title").textContent = state.lib.name;
    $("facts").textContent = `${state.lib.variants.length} variants · ${state.lib.database.kind} ${state.lib.database.where}`
      + (state.lib.blind ? " · blind: variants as codes, each rater sees only their own ratings and notes" : "");
    $("ratings-csv").hidden = !!state.lib.blind;
    if (state.lib.gallery) {
      $("gallery").href = state.lib.gallery;
      $("gallery").hidden = false;
    }
    await loadReviews();
    document.body.dataset.ready = "1";
    requestAnimationFrame(tick);
    setInterval(() => { if (!document.hidden) refresh(); }, 10000);
  }

  window.impressReview = { state, seekFrame, setPlaying };
  start();
})();
