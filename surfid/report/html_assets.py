"""The report page's style sheet and 3-D viewer script, inlined by :mod:`surfid.report.html`."""

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;color:#222;
background:#fafafa}
header{background:#263238;color:#fff;padding:12px 24px}
header h1{margin:0;font-size:20px} header p{margin:4px 0 0;font-size:13px;color:#cfd8dc}
main{padding:8px 24px 40px;max-width:1200px}
h2{font-size:17px;border-bottom:1px solid #ddd;padding-bottom:4px;margin-top:28px}
table{border-collapse:collapse;font-size:13px}
table.summary>tbody>tr>td,table.summary>tbody>tr>th{border-bottom:1px solid #e0e0e0;
padding:6px 8px;vertical-align:top;text-align:left}
table.params td{padding:1px 6px;border:none} td.k{color:#555;white-space:nowrap}
table.kv td{padding:2px 8px;border-bottom:1px solid #eee;font-size:12px;word-break:break-all}
.sw{display:inline-block;width:14px;height:14px;border-radius:3px}
.warn{color:#b71c1c} .undet{color:#b71c1c}
figure{margin:0 0 8px}
svg.plot{max-width:100%;height:auto;background:#fff;border:1px solid #e0e0e0;display:block}
#viewer-wrap{position:relative;background:#fff;border:1px solid #ccc;width:100%;max-width:1100px}
#viewer{display:block;width:100%;height:560px;cursor:grab;touch-action:none}
#viewer-ui{font-size:12px;margin:6px 0}
#viewer-ui label{margin-right:14px}
.tag{display:inline-block;font-size:11px;padding:0 5px;border-radius:3px;background:#eceff1}
.tag.repair{background:#fff3e0}.tag.skip,.tag.invalid,.tag.gap{background:#ffebee}.tag.warning{background:#fff8e1}
ul.warnings{font-size:13px} ul.warnings li{margin:3px 0}
.legend span{margin-right:12px;font-size:12px}
"""

_JS = r"""
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("surfid-scene").textContent);
  var canvas = document.getElementById("viewer");
  var ctx = canvas.getContext("2d");
  var show = {points: true, path: true, surfaces: true};
  var state = {yaw: -0.9, pitch: 0.45, zoom: 1.0, panX: 0, panY: 0};
  var initial = JSON.parse(JSON.stringify(state));
  var api = {draws: 0, state: state};
  window.surfidViewer = api;

  // bounding box of everything, for centring and scale
  var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  function grow(p) {
    if (!p) { return; }
    for (var k = 0; k < 3; k++) {
      if (p[k] < lo[k]) { lo[k] = p[k]; }
      if (p[k] > hi[k]) { hi[k] = p[k]; }
    }
  }
  data.points.forEach(grow);
  data.path.forEach(grow);
  data.surfaces.forEach(function (s) { s.lines.forEach(function (l) { l.forEach(grow); }); });
  if (!isFinite(lo[0])) { lo = [-1, -1, -1]; hi = [1, 1, 1]; }
  var centre = [0, 1, 2].map(function (k) { return 0.5 * (lo[k] + hi[k]); });
  var radius = 0.5 * Math.sqrt(Math.pow(hi[0] - lo[0], 2) + Math.pow(hi[1] - lo[1], 2) +
                               Math.pow(hi[2] - lo[2], 2)) || 1;

  function rgb(c, a) {
    return "rgba(" + Math.round(255 * c[0]) + "," + Math.round(255 * c[1]) + "," +
           Math.round(255 * c[2]) + "," + (a === undefined ? 1 : a) + ")";
  }

  // orthographic camera: rotate about base z (yaw), then tilt (pitch); z up on screen
  function basis() {
    var cy = Math.cos(state.yaw), sy = Math.sin(state.yaw);
    var cp = Math.cos(state.pitch), sp = Math.sin(state.pitch);
    var right = [cy, sy, 0];
    var up = [-sy * sp, cy * sp, cp];
    var toward = [sy * cp, -cy * cp, sp];
    return {r: right, u: up, f: toward};
  }

  function size() {
    var dpr = window.devicePixelRatio || 1;
    var w = canvas.clientWidth || 800, h = canvas.clientHeight || 560;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr);
      canvas.height = Math.round(h * dpr);
    }
    return {w: canvas.width, h: canvas.height, dpr: dpr};
  }

  function projector(b, sz) {
    var s = state.zoom * 0.45 * Math.min(sz.w, sz.h) / radius;
    var cx = sz.w / 2 + state.panX * sz.dpr, cy = sz.h / 2 + state.panY * sz.dpr;
    return function (p) {
      var x = p[0] - centre[0], y = p[1] - centre[1], z = p[2] - centre[2];
      return [cx + s * (x * b.r[0] + y * b.r[1] + z * b.r[2]),
              cy - s * (x * b.u[0] + y * b.u[1] + z * b.u[2]),
              x * b.f[0] + y * b.f[1] + z * b.f[2]];
    };
  }

  function drawAxes(b, sz) {
    var o = [48 * sz.dpr, sz.h - 48 * sz.dpr], L = 32 * sz.dpr;
    var names = ["x", "y", "z"], cols = ["#d32f2f", "#388e3c", "#1976d2"];
    ctx.lineWidth = 2 * sz.dpr;
    ctx.font = (11 * sz.dpr) + "px sans-serif";
    for (var k = 0; k < 3; k++) {
      var e = [0, 0, 0];
      e[k] = 1;
      var px = e[0] * b.r[0] + e[1] * b.r[1] + e[2] * b.r[2];
      var py = e[0] * b.u[0] + e[1] * b.u[1] + e[2] * b.u[2];
      ctx.strokeStyle = cols[k];
      ctx.fillStyle = cols[k];
      ctx.beginPath();
      ctx.moveTo(o[0], o[1]);
      ctx.lineTo(o[0] + L * px, o[1] - L * py);
      ctx.stroke();
      ctx.fillText(names[k], o[0] + (L + 6 * sz.dpr) * px - 3 * sz.dpr,
                   o[1] - (L + 6 * sz.dpr) * py + 4 * sz.dpr);
    }
  }

  function draw() {
    var sz = size(), b = basis(), P = projector(b, sz);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, sz.w, sz.h);
    if (show.path && data.path.length) {
      ctx.strokeStyle = "rgba(90,90,90,0.55)";
      ctx.lineWidth = 1 * sz.dpr;
      ctx.beginPath();
      var pen = false;
      for (var i = 0; i < data.path.length; i++) {
        var p = data.path[i];
        if (!p) { pen = false; continue; }
        var q = P(p);
        if (pen) { ctx.lineTo(q[0], q[1]); } else { ctx.moveTo(q[0], q[1]); pen = true; }
      }
      ctx.stroke();
    }
    if (show.points) {
      var proj = data.points.map(function (p) { var q = P(p); q.push(p[3]); return q; });
      proj.sort(function (a, c) { return a[2] - c[2]; });
      var r = 1.6 * sz.dpr;
      for (var j = 0; j < proj.length; j++) {
        var lab = proj[j][3];
        ctx.fillStyle = lab >= 0 ? rgb(data.colors[lab % data.colors.length], 0.85)
                                 : "rgba(120,120,120,0.6)";
        ctx.fillRect(proj[j][0] - r, proj[j][1] - r, 2 * r, 2 * r);
      }
    }
    if (show.surfaces) {
      ctx.lineWidth = 1.2 * sz.dpr;
      data.surfaces.forEach(function (s) {
        ctx.strokeStyle = rgb(s.color, 0.9);
        s.lines.forEach(function (line) {
          ctx.beginPath();
          for (var k = 0; k < line.length; k++) {
            var q = P(line[k]);
            if (k === 0) { ctx.moveTo(q[0], q[1]); } else { ctx.lineTo(q[0], q[1]); }
          }
          ctx.stroke();
        });
      });
    }
    drawAxes(b, sz);
    ctx.fillStyle = "#555";
    ctx.font = (11 * sz.dpr) + "px sans-serif";
    ctx.fillText("yaw " + (state.yaw * 180 / Math.PI).toFixed(0) + "°, pitch " +
                 (state.pitch * 180 / Math.PI).toFixed(0) + "°, zoom " + state.zoom.toFixed(2),
                 10 * sz.dpr, 16 * sz.dpr);
    api.draws += 1;
  }
  api.draw = draw;

  var drag = null;
  canvas.addEventListener("pointerdown", function (ev) {
    drag = {x: ev.clientX, y: ev.clientY, pan: ev.shiftKey || ev.button === 2};
    if (canvas.setPointerCapture) { canvas.setPointerCapture(ev.pointerId); }
    canvas.style.cursor = "grabbing";
  });
  canvas.addEventListener("pointermove", function (ev) {
    if (!drag) { return; }
    var dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
    drag.x = ev.clientX;
    drag.y = ev.clientY;
    if (drag.pan) {
      state.panX += dx;
      state.panY += dy;
    } else {
      state.yaw -= dx * 0.01;
      state.pitch = Math.max(-1.55, Math.min(1.55, state.pitch + dy * 0.01));
    }
    draw();
  });
  function end() { drag = null; canvas.style.cursor = "grab"; }
  canvas.addEventListener("pointerup", end);
  canvas.addEventListener("pointercancel", end);
  canvas.addEventListener("contextmenu", function (ev) { ev.preventDefault(); });
  canvas.addEventListener("wheel", function (ev) {
    ev.preventDefault();
    state.zoom = Math.max(0.05, Math.min(200, state.zoom * Math.exp(-ev.deltaY * 0.0015)));
    draw();
  }, {passive: false});
  canvas.addEventListener("dblclick", function () {
    Object.keys(initial).forEach(function (k) { state[k] = initial[k]; });
    draw();
  });
  ["points", "path", "surfaces"].forEach(function (k) {
    var box = document.getElementById("show-" + k);
    if (box) { box.addEventListener("change", function () { show[k] = box.checked; draw(); }); }
  });
  window.addEventListener("resize", draw);
  draw();
})();
"""
