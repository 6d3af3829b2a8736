/* insgnss report.html: interactive plots (uPlot, inlined) and sortable tables. Reads the JSON of
   the element #plot-data; draws nothing it cannot find. Every plot of a page shares its time axis:
   a zoom (drag, wheel) or pan (shift + drag) on one sets the same range on all; double-click resets.
   Plots are built as they come near the screen (#all: at once; printing builds them all).
   window.__insgnss exposes the plots' x ranges so that a test script can zoom and read them back
   (__insgnss.selftest()). */
(function () {
  "use strict";
  var T0 = performance.now();
  var D = JSON.parse((document.getElementById("plot-data") || {textContent: "{}"}).textContent || "{}");
  var plots = {}, syncing = false, track = null;
  var OUTAGE = "rgba(255,140,0,0.16)", CUT = "rgba(120,80,200,0.13)";
  var COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
                "#7f7f7f", "#ff7f0e"];
  var api = window.__insgnss = {
    plots: plots, ready: false, render_ms: null,
    range: function (name) { var s = plots[name] && plots[name].scales.x; return s ? [s.min, s.max] : null; },
    zoom: function (name, a, b) { plots[name].setScale("x", {min: a, max: b}); },  // applied in a microtask
    names: function () { return Object.keys(plots).concat(Object.keys(pending)); }
  };

  function spans(u) {  // outage and visibility-cut shading, under the series
    var ctx = u.ctx, top = u.bbox.top, h = u.bbox.height;
    [[D.outages || [], OUTAGE], [D.visibility || [], CUT]].forEach(function (w) {
      ctx.fillStyle = w[1];
      w[0].forEach(function (ab) {
        var x0 = u.valToPos(ab[0], "x", true), x1 = u.valToPos(ab[1], "x", true);
        ctx.fillRect(x0, top, Math.max(x1 - x0, 1), h);
      });
    });
  }

  function syncAll(u) {
    if (syncing) return;
    syncing = true;
    var s = u.scales.x;
    shared = [s.min, s.max];
    Object.keys(plots).forEach(function (k) {
      var p = plots[k];
      if (p !== u && p.linked && p.scales.x && (p.scales.x.min !== s.min || p.scales.x.max !== s.max))
        p.setScale("x", {min: s.min, max: s.max});
    });
    if (track) track.highlight(s.min, s.max);
    syncing = false;
  }

  function wheelZoom(u) {  // wheel: zoom the time axis about the cursor; shift + drag: pan
    var over = u.over;
    over.addEventListener("wheel", function (e) {
      e.preventDefault();
      var s = u.scales.x, x = u.posToVal(e.offsetX, "x"), f = e.deltaY < 0 ? 0.8 : 1.25;
      u.setScale("x", {min: x - (x - s.min) * f, max: x + (s.max - x) * f});
    }, {passive: false});
    over.addEventListener("mousedown", function (e) {
      if (!e.shiftKey) return;
      e.stopPropagation();
      var x0 = e.clientX, s = {min: u.scales.x.min, max: u.scales.x.max}, per = (s.max - s.min) / u.bbox.width *
        devicePixelRatio;
      function move(ev) { var d = (ev.clientX - x0) * per; u.setScale("x", {min: s.min - d, max: s.max - d}); }
      function up() { document.removeEventListener("mousemove", move); document.removeEventListener("mouseup", up); }
      document.addEventListener("mousemove", move);
      document.addEventListener("mouseup", up);
    }, true);
  }

  function width(el) { return Math.max(320, (el.clientWidth || 900) - 8); }

  /* A time plot: spec = {title, unit, x: [...], series: [{label, y, color, dash}], band: [[i_hi, i_lo, fill]]}.
     Built when it comes near the screen (a long page draws only what is seen); a linked plot built
     late takes the current shared range. */
  var pending = {}, extent = {}, shared = null;
  var observer = "IntersectionObserver" in window ? new IntersectionObserver(function (entries) {
    entries.forEach(function (e) { if (e.isIntersecting) { observer.unobserve(e.target); build(e.target.dataset.plot); } });
  }, {rootMargin: "600px 0px"}) : null;

  function build(name) { if (pending[name]) pending[name](); return plots[name]; }
  api.buildAll = function () { Object.keys(pending).forEach(build); };

  function timePlot(el, name, spec) {
    var div = document.createElement("div");
    div.className = "plot";
    div.dataset.plot = name;
    div.style.minHeight = (spec.height || 200) + 70 + "px";
    el.appendChild(div);
    extent[name] = spec.x.length ? [spec.x[0], spec.x[spec.x.length - 1]] : null;
    pending[name] = function () {
      delete pending[name];
      var data = [spec.x], series = [{label: spec.xlabel && spec.linked === false ? spec.xlabel : "t (s)", value: function (u, v) { return v == null ? "" : v.toFixed(2); }}];
      spec.series.forEach(function (s, i) {
        data.push(s.y);
        series.push({label: s.label, stroke: s.color || COLORS[i % COLORS.length], width: s.width || 1,
                     dash: s.dash, points: {show: !!spec.points}, spanGaps: !!spec.spanGaps,
                     value: function (u, v) { return v == null ? "—" : v.toPrecision(4) + " " + spec.unit; }});
      });
      var linked = spec.linked !== false;
      var opts = {
        title: spec.title, width: width(el), height: spec.height || 200, series: series,
        scales: {x: {time: false}},
        axes: [{label: spec.xlabel || "", size: spec.xlabel ? 40 : 30},
               {label: spec.unit, size: 60, values: function (u, vals) { return vals.map(function (v) { return +v.toPrecision(6); }); }}],
        bands: (spec.band || []).map(function (b) { return {series: [b[0], b[1]], fill: b[2]}; }),
        cursor: linked ? {sync: {key: "insgnss"}, drag: {x: true, y: false}} : {drag: {x: true, y: false}},
        legend: {live: true},
        hooks: {drawClear: linked ? [spans] : [],
                setScale: [function (u, key) { if (key === "x" && linked) syncAll(u); }]}
      };
      div.style.minHeight = "";
      var u = new uPlot(opts, data, div);
      u.linked = linked;
      wheelZoom(u);
      if (linked) u.over.addEventListener("dblclick", function () { resetAll(); });
      plots[name] = u;
      if (linked && shared) u.setScale("x", {min: shared[0], max: shared[1]});
    };
    if (observer) observer.observe(div); else build(name);
  }

  function resetAll() {
    var lo = Infinity, hi = -Infinity;
    Object.keys(extent).forEach(function (k) {
      var p = plots[k];
      if (extent[k] && (!p || p.linked)) { lo = Math.min(lo, extent[k][0]); hi = Math.max(hi, extent[k][1]); }
    });
    shared = null;
    if (isFinite(lo)) Object.keys(plots).forEach(function (k) { if (plots[k].linked) plots[k].setScale("x", {min: lo, max: hi}); });
    shared = null;
    if (track) track.highlight(-Infinity, Infinity);
  }
  api.reset = resetAll;

  function scaled(a, k) { return a.map(function (v) { return v == null ? null : v * k; }); }

  function errorPlots(el) {
    var blocks = [["pos", "Position error", "m", ["e", "n", "u"], ["East", "North", "Up"]],
                  ["vel", "Velocity error", "m/s", ["e", "n", "u"], ["East", "North", "Up"]],
                  ["att", "Attitude error", "deg", ["r", "p", "h"], ["Roll", "Pitch", "Heading"]]];
    blocks.forEach(function (b) {
      var d = D[b[0]];
      if (!d) return;
      b[3].forEach(function (c, i) {
        timePlot(el, b[0] + "_" + c, {
          title: b[1] + " — " + b[4][i], unit: b[2], x: d.t, height: 170,
          series: [{label: b[4][i] + " error", y: d[c], color: COLORS[i]},
                   {label: "+3σ", y: scaled(d["s" + c], 3), color: "#888", dash: [4, 3]},
                   {label: "−3σ", y: scaled(d["s" + c], -3), color: "#888", dash: [4, 3]}],
          band: [[2, 3, "rgba(130,130,130,0.13)"]]
        });
      });
    });
    if (D.horizontal) {
      var s = [{label: "Horizontal error", y: D.horizontal.h, color: COLORS[0], width: 1.5}];
      if (D.forward_horizontal && D.forward_horizontal.t.length === D.horizontal.t.length)
        s.push({label: "Forward run", y: D.forward_horizontal.h, color: COLORS[1]});
      timePlot(el, "horizontal", {title: "Horizontal position error", unit: "m", x: D.horizontal.t, series: s});
    }
  }

  function statePlots(el) {
    var s = D.state;
    if (!s) return;
    timePlot(el, "sigma", {title: "Filter 1σ (from P)", unit: "m", x: s.t, height: 170,
      series: [{label: "Horizontal σ", y: s.sigma_h, color: COLORS[0]}, {label: "Up σ", y: s.sigma_u, color: COLORS[2]}]});
    if (s.n_sats) timePlot(el, "sats", {title: "Satellites used", unit: "", x: s.t, height: 140,
      series: [{label: "Satellites", y: s.n_sats, color: COLORS[3]}]});
  }

  /* The trajectory on a plain canvas: ENU metres, equal scale, coloured by fix status or σ; GNSS
     outages drawn thick and dashed, visibility cuts in violet; wheel zooms, drag pans, double-click resets. */
  var SIGMA_CLASSES = [[0.05, "#1a9850", "σ < 5 cm"], [0.2, "#91cf60", "< 20 cm"], [1, "#fee08b", "< 1 m"],
                       [5, "#fc8d59", "< 5 m"], [Infinity, "#d73027", "≥ 5 m"]];
  var STATUS_COLORS = ["#1a9850", "#f39c12", "#d73027"];

  function trajectory(el) {
    var tr = D.track;
    if (!tr || !tr.e || tr.e.length < 2) return null;
    var canvas = document.createElement("canvas"), dpr = window.devicePixelRatio || 1;
    var W = width(el), H = Math.min(560, Math.max(360, Math.round(W * 0.55)));
    canvas.style.width = W + "px"; canvas.style.height = H + "px";
    canvas.width = W * dpr; canvas.height = H * dpr;
    el.appendChild(canvas);
    var ctx = canvas.getContext("2d"), n = tr.e.length;
    var emin = Math.min.apply(null, tr.e), emax = Math.max.apply(null, tr.e);
    var nmin = Math.min.apply(null, tr.n), nmax = Math.max.apply(null, tr.n);
    var view, hl = null;
    function fit() {
      var s = Math.min((W - 40) / Math.max(emax - emin, 1), (H - 40) / Math.max(nmax - nmin, 1));
      view = {s: s, cx: (emin + emax) / 2, cy: (nmin + nmax) / 2};
    }
    function px(i) { return [W / 2 + (tr.e[i] - view.cx) * view.s, H / 2 - (tr.n[i] - view.cy) * view.s]; }
    function inWin(t, wins) { for (var k = 0; k < wins.length; k++) if (t >= wins[k][0] && t < wins[k][1]) return true; return false; }
    function colour(i) {
      if (tr.status) return STATUS_COLORS[tr.status[i]];
      var v = tr.sigma_h[i];
      for (var k = 0; k < SIGMA_CLASSES.length; k++) if (v == null || v < SIGMA_CLASSES[k][0]) return SIGMA_CLASSES[k][1];
      return SIGMA_CLASSES[SIGMA_CLASSES.length - 1][1];
    }
    function draw() {
      ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
      ctx.clearRect(0, 0, W, H);
      ctx.lineCap = "round";
      var style = null, p;
      for (var i = 0; i < n - 1; i++) {  // one path per run of segments drawn alike
        var t = tr.t[i], out = tr.gnss ? !tr.gnss[i] : inWin(t, D.outages || []), cut = inWin(t, D.visibility || []);
        var dim = hl && (t < hl[0] || t > hl[1]);
        var s = (out ? "#000" : cut ? "#7b4fc8" : colour(i)) + (dim ? "d" : "") + (out ? "o" : cut ? "c" : "");
        if (s !== style) {
          if (style !== null) ctx.stroke();
          style = s;
          ctx.globalAlpha = dim ? 0.18 : 1;
          ctx.strokeStyle = out ? "#000" : cut ? "#7b4fc8" : colour(i);
          ctx.lineWidth = out || cut ? 3.5 : 2;
          ctx.setLineDash(out ? [6, 4] : []);
          ctx.beginPath();
          p = px(i); ctx.moveTo(p[0], p[1]);
        }
        p = px(i + 1); ctx.lineTo(p[0], p[1]);
      }
      if (style !== null) ctx.stroke();
      ctx.globalAlpha = 1; ctx.setLineDash([]);
      [[0, "Start", "#1f3b57"], [n - 1, "End", "#b42318"]].forEach(function (m) {
        var p = px(m[0]);
        ctx.fillStyle = m[2]; ctx.beginPath(); ctx.arc(p[0], p[1], 5, 0, 2 * Math.PI); ctx.fill();
        ctx.font = "bold 12px sans-serif"; ctx.fillText(m[1], p[0] + 8, p[1] - 6);
      });
      // scale bar: a round length near 1/5 of the width
      var metres = (W / 5) / view.s, p10 = Math.pow(10, Math.floor(Math.log10(metres)));
      var len = [1, 2, 5, 10].map(function (k) { return k * p10; }).filter(function (v) { return v <= metres; }).pop() || p10;
      ctx.fillStyle = "#333"; ctx.fillRect(14, H - 18, len * view.s, 3);
      ctx.font = "11px sans-serif"; ctx.fillText(len >= 1000 ? len / 1000 + " km" : len + " m", 14, H - 24);
      ctx.fillText("N ↑", W - 34, 18);
    }
    fit(); draw();
    canvas.addEventListener("wheel", function (e) {
      e.preventDefault();
      var f = e.deltaY < 0 ? 1.25 : 0.8, x = e.offsetX, y = e.offsetY;
      var ex = view.cx + (x - W / 2) / view.s, ny = view.cy - (y - H / 2) / view.s;
      view.s *= f; view.cx = ex - (x - W / 2) / view.s; view.cy = ny + (y - H / 2) / view.s; draw();
    }, {passive: false});
    canvas.addEventListener("mousedown", function (e) {
      var x0 = e.clientX, y0 = e.clientY, c = {x: view.cx, y: view.cy};
      function move(ev) { view.cx = c.x - (ev.clientX - x0) / view.s; view.cy = c.y + (ev.clientY - y0) / view.s; draw(); }
      function up() { document.removeEventListener("mousemove", move); document.removeEventListener("mouseup", up); }
      document.addEventListener("mousemove", move); document.addEventListener("mouseup", up);
    });
    canvas.addEventListener("dblclick", function () { fit(); resetAll(); hl = null; draw(); });
    var legend = document.createElement("div");
    legend.className = "legend";
    var items = tr.status ? tr.status_names.map(function (s, i) { return [STATUS_COLORS[i], "carrier " + s]; })
      : SIGMA_CLASSES.map(function (c) { return [c[1], c[2]]; });
    items.push(["#000", "GNSS outage"]);
    if ((D.visibility || []).length) items.push(["#7b4fc8", "visibility cut"]);
    legend.appendChild(document.createTextNode(tr.status ? "Colour: fix status. " : "Colour: horizontal 1σ. "));
    items.forEach(function (it) {  // text nodes only: names from the data file are never markup
      var span = document.createElement("span"), swatch = document.createElement("i");
      swatch.style.background = it[0];
      span.appendChild(swatch);
      span.appendChild(document.createTextNode(it[1]));
      legend.appendChild(span);
    });
    el.appendChild(legend);
    return {highlight: function (a, b) {
      var x = tr.t, full = a <= x[0] && b >= x[x.length - 1];
      hl = full ? null : [a, b]; draw();
    }};
  }

  /* compare / sweep overlays: D.overlays = [{name, title, unit, xlabel, time, points, series: [{label, x, y}]}];
     series with their own x are joined on the union of the x values (uPlot.join). */
  function overlays(el) {
    (D.overlays || []).forEach(function (o, k) {
      var joined = uPlot.join(o.series.map(function (s) { return [s.x, s.y]; }));
      timePlot(el, o.name || "overlay" + k, {title: o.title, unit: o.unit, xlabel: o.xlabel, x: joined[0], height: 280,
        linked: o.time !== false, points: !!o.points, spanGaps: true,
        series: o.series.map(function (s, i) { return {label: s.label, y: joined[i + 1], color: COLORS[i % COLORS.length], width: 1.3}; })});
    });
  }

  function sortable() {  // click a header: sort by that column (numbers by value), again: reverse
    Array.prototype.forEach.call(document.querySelectorAll("table.sortable"), function (table) {
      Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, col) {
        th.title = "sort";
        th.addEventListener("click", function () {
          var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows), dir = th.dataset.dir === "1" ? -1 : 1;
          Array.prototype.forEach.call(table.tHead.rows[0].cells, function (h) { delete h.dataset.dir; });
          th.dataset.dir = dir === 1 ? "1" : "-1";
          function key(r) { var c = r.cells[col], v = c && c.dataset.v; return v !== undefined && v !== "" ? +v : (c ? c.textContent : ""); }
          rows.sort(function (a, b) {
            var x = key(a), y = key(b);
            if (typeof x === "number" && typeof y === "number") return (x - y) * dir;
            if (typeof x === "number") return -1;
            if (typeof y === "number") return 1;
            return String(x).localeCompare(String(y)) * dir;
          });
          rows.forEach(function (r) { body.appendChild(r); });
        });
      });
    });
  }

  /* For tests (headless Chromium): what a reader's first screen holds, the x ranges before and
     after a scripted zoom and a wheel turn, the visible text, and how long the page took. */
  api.selftest = function () {
    var out = {viewport: [innerWidth, innerHeight], page_ms: api.page_ms, render_ms: api.render_ms,
               stages: api.stages, rects: {}, text: document.body.innerText, pending_at_ready: Object.keys(pending)};
    Array.prototype.forEach.call(document.querySelectorAll("[data-probe]"), function (e) {
      var r = e.getBoundingClientRect();
      out.rects[e.dataset.probe] = [r.left, r.top, r.right, r.bottom];
    });
    function later(f, ms) { return new Promise(function (ok) { setTimeout(function () { ok(f()); }, ms === undefined ? 50 : ms); }); }
    var t = performance.now();
    api.buildAll();  // every plot below the first screen at once; uPlot draws them in a microtask
    var name;
    return later(function () {
      out.build_all_ms = performance.now() - t;
      out.plots = api.names();
      name = plots.pos_e ? "pos_e" : plots.horizontal ? "horizontal" : api.names()[0];
    }, 0).then(function () {
      if (!name) return;
      var x = plots[name].data[0], a = x[0], b = x[x.length - 1];
      out.zoom_plot = name;
      out.before = api.range(name);
      out.asked = [a + 0.25 * (b - a), a + 0.5 * (b - a)];
      api.zoom(name, out.asked[0], out.asked[1]);
    }).then(function () {
      return name && later(function () {  // uPlot commits scale changes in a microtask
        out.after = api.range(name);
        out.linked = api.names().filter(function (k) { return k !== name; }).map(function (k) { return [k, api.range(k)]; });
        var over = plots[name].over, r = over.getBoundingClientRect();  // a wheel turn over the plot, as a user zooms
        over.dispatchEvent(new WheelEvent("wheel", {deltaY: -100, clientX: r.left + r.width / 2,
                                                    clientY: r.top + r.height / 2, bubbles: true, cancelable: true}));
      });
    }).then(function () { return later(function () { if (name) out.wheel = api.range(name); return out; }); });
  };

  function fitAll(w) {
    Object.keys(plots).forEach(function (k) {
      var u = plots[k], el = u.root.parentNode.parentNode;
      u.setSize({width: w || width(el), height: u.height});
    });
  }
  window.addEventListener("beforeprint", function () { api.buildAll(); fitAll(680); });
  window.addEventListener("afterprint", function () { fitAll(); });
  var resizing = null;
  window.addEventListener("resize", function () { clearTimeout(resizing); resizing = setTimeout(function () { fitAll(); }, 150); });

  function start() {
    try {
      var tEl = document.getElementById("trajectory-plot"), eEl = document.getElementById("error-plots"),
          sEl = document.getElementById("state-plots"), oEl = document.getElementById("overlay-plots");
      var stages = api.stages = {parse: performance.now() - T0}, t = performance.now();
      function stage(name) { var now = performance.now(); stages[name] = now - t; t = now; }
      if (tEl) track = trajectory(tEl);
      stage("trajectory");
      if (eEl) errorPlots(eEl);
      stage("errors");
      if (sEl) statePlots(sEl);
      if (oEl) overlays(oEl);
      if (location.hash === "#all") api.buildAll();  // every plot at once (screenshots, printing)
      sortable();
      stage("rest");
    } finally {
      requestAnimationFrame(function () {  // after uPlot's first draw
        setTimeout(function () {
          api.render_ms = performance.now() - T0;  // this script: data parsed, plots built and drawn
          api.page_ms = performance.now();  // since navigation started: the page as a whole
          api.ready = true;
        }, 0);
      });
    }
  }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start); else start();
})();
