// The fleet's page (agent.page): the world drawn from GET /map as SVG, the vehicles and orders live from the
// server-sent events of GET /events, orders placed with POST /orders. No library, nothing from the internet.
// The map's units are metres: x = east, y = -north (north up).
"use strict";
(function () {
  const SVG = "http://www.w3.org/2000/svg";
  const COLORS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#e377c2", "#8c564b",
                  "#bcbd22", "#7f7f7f", "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd"];
  const TOKEN_KEY = "doorstep-token";
  const svg = document.getElementById("map");
  const layers = {};
  const shown = {};  // vehicle index -> {marker, trail, goal}
  let token = readToken();
  let retryMs = 1000;

  function readToken() {
    // a token given in the address's fragment (#token=...), which no request carries, kept for this tab only
    const m = location.hash.match(/token=([^&]+)/);
    if (m) {
      sessionStorage.setItem(TOKEN_KEY, decodeURIComponent(m[1]));
      history.replaceState(null, "", location.pathname);
    }
    return sessionStorage.getItem(TOKEN_KEY);
  }

  function headers(extra) {
    const h = Object.assign({}, extra || {});
    if (token) h.Authorization = "Bearer " + token;
    return h;
  }

  function color(i) { return COLORS[i % COLORS.length]; }

  function el(name, attrs, parent) {
    const e = document.createElementNS(SVG, name);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }

  function titled(e, text) { el("title", {}, e).textContent = text; return e; }

  function points(poly) { return poly.map((p) => p[1] + "," + (-p[0])).join(" "); }

  function setLive(on, text) {
    const live = document.getElementById("live");
    live.className = on ? "on" : "off";
    live.textContent = text;
  }

  function askToken() {
    document.getElementById("token-form").hidden = false;
    setLive(false, "token needed");
  }

  async function api(method, path, body) {
    const init = {method, cache: "no-store", headers: headers(body ? {"Content-Type": "application/json"} : {})};
    if (body) init.body = JSON.stringify(body);
    const r = await fetch(path, init);
    if (r.status === 401) { askToken(); throw new Error("this service needs its token"); }
    return {status: r.status, data: await r.json()};
  }

  // ------------------------------------------------------------------ the world
  function drawMap(m) {
    svg.textContent = "";
    const [n0, e0, n1, e1] = m.bounds, margin = 4;
    svg.setAttribute("viewBox", [e0 - margin, -n1 - margin, e1 - e0 + 2 * margin, n1 - n0 + 2 * margin].join(" "));
    for (const name of ["streets", "woods", "buildings", "courtyards", "cars", "trees", "fences", "poles", "cables",
                        "geofence", "goals", "trails", "addresses", "pads", "vehicles"]) {
      layers[name] = el("g", {class: name}, svg);
    }
    for (const s of m.streets) {
      const [a, b] = s.line;
      titled(el("line", {x1: a[1], y1: -a[0], x2: b[1], y2: -b[0], "stroke-width": s.width_m}, layers.streets), s.name);
    }
    for (const w of m.woods) el("polygon", {points: points(w)}, layers.woods);
    for (const b of m.buildings) el("polygon", {points: points(b)}, layers.buildings);
    for (const c of m.courtyards) el("polygon", {points: points(c)}, layers.courtyards);
    for (const c of m.cars) el("polygon", {points: points(c)}, layers.cars);
    for (const t of m.trees) el("circle", {cx: t[1], cy: -t[0], r: t[2]}, layers.trees);
    for (const f of m.fences) el("line", {x1: f[0][1], y1: -f[0][0], x2: f[1][1], y2: -f[1][0]}, layers.fences);
    for (const p of m.poles) el("circle", {cx: p[1], cy: -p[0], r: 0.35}, layers.poles);
    for (const c of m.cables) el("line", {x1: c[0][1], y1: -c[0][0], x2: c[1][1], y2: -c[1][0]}, layers.cables);
    if (m.geofence) {
      const f = m.geofence;
      el("rect", {x: f.east_min_m, y: -f.north_max_m, width: f.east_max_m - f.east_min_m,
                  height: f.north_max_m - f.north_min_m}, layers.geofence);
    }
    const select = document.getElementById("order-address");
    select.textContent = "";
    for (const a of m.addresses) {
      const dot = titled(el("circle", {cx: a.east_m, cy: -a.north_m, r: 0.9, "data-name": a.name}, layers.addresses),
                         a.name);
      dot.addEventListener("click", () => { select.value = a.name; });
      const option = document.createElement("option");
      option.value = option.textContent = a.name;
      select.appendChild(option);
    }
    for (const p of m.pads) {
      const r = p.radius_m;
      titled(el("rect", {x: p.east_m - r, y: -p.north_m - r, width: 2 * r, height: 2 * r, fill: color(p.index),
                         stroke: color(p.index), "data-index": p.index}, layers.pads), "pad of vehicle " + p.index);
      el("text", {x: p.east_m + r + 0.5, y: -p.north_m + r}, layers.pads).textContent = "pad " + p.index;
    }
    document.getElementById("world").textContent =
      m.mission + " in " + m.name + (m.source ? " (" + m.source + ")" : "");
  }

  // ------------------------------------------------------------------ the vehicles and orders, live
  function vehicleShapes(i) {
    const marker = el("g", {class: "vehicle", "data-index": i}, layers.vehicles);
    const body = el("path", {class: "body", d: "M 0 -2.4 L 1.5 1.4 L 0 0.6 L -1.5 1.4 Z", fill: color(i)}, marker);
    el("text", {x: 2, y: -1.6}, marker).textContent = String(i);
    return {marker, body, trail: trailOf(i), goal: goalOf(i)};
  }

  function trailOf(i) { return el("polyline", {stroke: color(i), "data-index": i, points: ""}, layers.trails); }

  function goalOf(i) {
    return el("circle", {class: "goal", r: 3, stroke: color(i), visibility: "hidden"}, layers.goals);
  }

  function showVehicle(v, ordersById) {
    const s = shown[v.index] || (shown[v.index] = vehicleShapes(v.index));
    if (v.north_m === null) return;
    s.marker.setAttribute("transform", "translate(" + v.east_m + "," + (-v.north_m) + ")");
    s.body.setAttribute("transform", "rotate(" + (v.heading_deg || 0) + ")");  // the label stays upright
    s.marker.dataset.north = v.north_m;
    s.marker.dataset.east = v.east_m;
    s.marker.dataset.state = v.state;
    s.trail.setAttribute("points", points(v.path));
    s.trail.dataset.points = v.path.length;
    const order = v.order === null ? null : ordersById[v.order];
    if (order) {
      s.goal.setAttribute("cx", order.east_m);
      s.goal.setAttribute("cy", -order.north_m);
    }
    s.goal.setAttribute("visibility", order ? "visible" : "hidden");
  }

  function cells(row, values) {
    for (const value of values) {
      const td = document.createElement("td");
      if (value instanceof Node) td.appendChild(value); else td.textContent = value;
      row.appendChild(td);
    }
    return row;
  }

  function swatch(i) {
    const span = document.createElement("span");
    span.className = "swatch";
    span.style.background = color(i);
    const wrap = document.createElement("span");
    wrap.append(span, String(i));
    return wrap;
  }

  function fmt(value, unit) { return value === null || value === undefined ? "-" : value + unit; }

  function update(state) {
    const ordersById = {};
    for (const o of state.orders) ordersById[o.id] = o;
    const vbody = document.querySelector("#vehicles tbody");
    vbody.textContent = "";
    for (const v of state.vehicles) {
      showVehicle(v, ordersById);
      const doing = v.halted ? "halted: " + v.halted : v.state +
        (v.giving_way_to === null ? "" : ", giving way to " + v.giving_way_to);
      const row = cells(document.createElement("tr"), [swatch(v.index), doing,
        fmt(v.mode, "") + (v.armed ? ", armed" : ""), fmt(v.battery_pct, " %"), fmt(v.alt_m, " m"),
        v.order === null ? "-" : String(v.order)]);
      row.dataset.index = v.index;
      vbody.appendChild(row);
    }
    const obody = document.querySelector("#orders tbody");
    obody.textContent = "";
    for (const o of state.orders.slice().reverse()) {
      const row = cells(document.createElement("tr"), [String(o.id),
        o.address || o.lat_deg.toFixed(6) + ", " + o.lon_deg.toFixed(6),
        o.vehicle === null ? "-" : swatch(o.vehicle), o.state, o.reason]);
      row.dataset.order = o.id;
      row.dataset.state = o.state;
      row.children[3].className = "state";
      row.children[4].className = "why";
      obody.appendChild(row);
    }
    document.getElementById("counts").textContent =
      "(" + Object.entries(state.counts).filter((kv) => kv[1]).map((kv) => kv[1] + " " + kv[0]).join(", ") + ")";
    document.getElementById("separation").textContent = state.closest_approach_m === null ? "" :
      "closest two vehicles have come: " + state.closest_approach_m + " m";
    svg.dataset.seq = state.seq;
  }

  function handle(block) {
    let event = "message";
    const data = [];
    for (const line of block.split("\n")) {
      if (line.startsWith("event:")) event = line.slice(6).trim();
      else if (line.startsWith("data:")) data.push(line.slice(5).replace(/^ /, ""));
      else if (line.startsWith("retry:")) retryMs = Number(line.slice(6)) || retryMs;
    }
    if (event === "state" && data.length) update(JSON.parse(data.join("\n")));
  }

  // the event stream read with fetch (EventSource cannot send the token's header), reconnecting after retryMs
  async function follow() {
    for (;;) {
      try {
        const r = await fetch("/events", {cache: "no-store", headers: headers({Accept: "text/event-stream"})});
        if (r.status === 401) { askToken(); return; }
        if (!r.ok) throw new Error("HTTP " + r.status);
        setLive(true, "live");
        const reader = r.body.getReader(), decoder = new TextDecoder();
        let buffer = "";
        for (;;) {
          const {value, done} = await reader.read();
          if (done) break;
          buffer += decoder.decode(value, {stream: true}).replace(/\r\n?/g, "\n");
          let end;
          while ((end = buffer.indexOf("\n\n")) >= 0) {
            handle(buffer.slice(0, end));
            buffer = buffer.slice(end + 2);
          }
        }
      } catch (e) {
        console.warn("event stream:", e);
      }
      setLive(false, "reconnecting");
      await new Promise((resolve) => setTimeout(resolve, retryMs));
    }
  }

  async function order(ev) {
    ev.preventDefault();
    const out = document.getElementById("order-result");
    const body = {address: document.getElementById("order-address").value,
                  drop: document.getElementById("order-drop").value};
    try {
      const {status, data} = await api("POST", "/orders", body);
      if (status === 200 || status === 201) {
        out.textContent = "order " + data.id + ": " + data.state + " (" + data.address + ")";
        out.dataset.order = data.id;
      } else {
        out.textContent = "refused: " + (data.field ? data.field + ": " : "") + data.error;
      }
    } catch (e) {
      out.textContent = e.message;
    }
  }

  async function start() {
    try {
      const {status, data} = await api("GET", "/map");
      if (status !== 200) throw new Error(data.error);
      drawMap(data);
      follow();
    } catch (e) {
      document.getElementById("legend").textContent = "could not load the map: " + e.message;
    }
  }

  document.getElementById("order-form").addEventListener("submit", order);
  document.getElementById("token-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    token = document.getElementById("token").value;
    sessionStorage.setItem(TOKEN_KEY, token);
    document.getElementById("token-form").hidden = true;
    start();
  });
  start();
})();
