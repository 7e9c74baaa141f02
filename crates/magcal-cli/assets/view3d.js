// The report's 3-D view: the raw cloud (centred on the offset, scaled by the fitted field) and
// the calibrated one, turned with the mouse. The points come from the page (magcalView3d); the
// circles are the unit sphere's great circles. Once drawn, the page is marked
// data-view3d="drawn"; an error in the body's scriptError data (the browser test reads both).
(function () {
  window.addEventListener('error', function (e) { document.body.dataset.scriptError = String(e.message); });
  var raw = window.magcalView3d.raw, cal = window.magcalView3d.cal;
  var yaw = 0.6, pitch = 0.35, last = null;

  function draw(id, pts, colour) {
    var c = document.getElementById(id), g = c.getContext('2d'), w = c.width, h = c.height;
    var s = 0.36 * Math.min(w, h);
    var cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    function at(x, y, z) {
      var X = cy * x - sy * y, Y = sy * x + cy * y;
      return [w / 2 + s * X, h / 2 - s * (cp * z - sp * Y)];
    }
    g.clearRect(0, 0, w, h);
    g.strokeStyle = '#bbb';
    for (var k = 0; k < 3; k++) {
      g.beginPath();
      for (var i = 0; i <= 72; i++) {
        var t = i / 72 * 2 * Math.PI, a = Math.cos(t), b = Math.sin(t);
        var p = k == 0 ? at(a, b, 0) : k == 1 ? at(a, 0, b) : at(0, a, b);
        if (i) g.lineTo(p[0], p[1]); else g.moveTo(p[0], p[1]);
      }
      g.stroke();
    }
    var axes = [[1.25, 0, 0, 'x'], [0, 1.25, 0, 'y'], [0, 0, 1.25, 'z']];
    g.fillStyle = '#444';
    g.font = '13px sans-serif';
    axes.forEach(function (e) {
      var o = at(0, 0, 0), p = at(e[0], e[1], e[2]);
      g.beginPath(); g.moveTo(o[0], o[1]); g.lineTo(p[0], p[1]); g.stroke();
      g.fillText(e[3], p[0] + 3, p[1]);
    });
    g.fillStyle = colour;
    for (var i = 0; i + 2 < pts.length; i += 3) {
      var p = at(pts[i], pts[i + 1], pts[i + 2]);
      g.fillRect(p[0] - 1, p[1] - 1, 2, 2);
    }
  }

  function redraw() {
    draw('raw3d', raw, 'rgba(110,110,110,0.6)');
    draw('cal3d', cal, 'rgba(31,119,180,0.6)');
  }

  ['raw3d', 'cal3d'].forEach(function (id) {
    var c = document.getElementById(id);
    c.addEventListener('mousedown', function (e) { last = [e.clientX, e.clientY]; });
    c.addEventListener('mousemove', function (e) {
      if (!last) return;
      yaw += 0.01 * (e.clientX - last[0]);
      pitch += 0.01 * (e.clientY - last[1]);
      last = [e.clientX, e.clientY];
      redraw();
    });
  });
  window.addEventListener('mouseup', function () { last = null; });
  redraw();
  document.body.dataset.view3d = 'drawn';
})();
