// imageglove live view: the event stream, the status table and the 3D hand.
//
// The hand is drawn the way the thesis shows its skin (fig. 3.2): every phalanx a capsule
// (a cylinder of the digit's radius with a sphere at each joint), each fingertip cap a
// sphere in its colour, the palm the renderer's rounded slab with the printed marker on it.
// Everything is ray cast per pixel in the palm frame (mm) into a depth buffer, so what is
// in front is in front from every side; the image is rendered at twice the canvas's
// resolution and scaled down (anti-aliasing). The server computes the joint positions from
// the angles with the glove's hand model: the page only draws them.
//
// For tests and tools: window.imageglove = {frames, last, drawnSeq, config, view,
// jointScreen(digit, k) -> [x, y]}, and data-* attributes on <body> and the table rows.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const DIGITS = ["thumb", "index", "middle", "ring", "little"];
  const BG = [24, 28, 34];
  const FOV = (30 * Math.PI) / 180;
  const DEFAULT_VIEW = { yaw: -0.4, pitch: 0.3, zoom: 1.0 };
  const LOST_RGB = [128, 134, 144];

  const view = { yaw: DEFAULT_VIEW.yaw, pitch: DEFAULT_VIEW.pitch, zoom: DEFAULT_VIEW.zoom,
                 follow: false };
  let config = null;
  let last = null;
  let dirty = true;
  let drawn = null; // {seq, joints: [digit][k] -> [x, y] canvas px}
  let videoStarted = false;

  const api = {
    frames: 0,
    last: null,
    drawnSeq: 0,
    draws: 0,
    renderMs: null,
    config: null,
    view,
    /** Canvas pixel [x, y] of joint k (0..3: joint 1, 2, 3, tip) of a digit (name or
     *  index) as last drawn; null before the digit was drawn. */
    jointScreen(digit, k) {
      const i = typeof digit === "number" ? digit : DIGITS.indexOf(digit);
      if (!drawn || i < 0 || !drawn.joints[i]) return null;
      const p = drawn.joints[i][k];
      return p ? [p[0], p[1]] : null;
    },
    redraw() { dirty = true; },
    /** Whether a redraw is due (a frame or a turn of the view not drawn yet). */
    pending() { return dirty; },
  };
  window.imageglove = api;

  // ------------------------------------------------------------------ small vector maths

  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const len = (a) => Math.sqrt(dot(a, a));
  const normalize = (a) => { const l = len(a) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };
  const matmul = (A, B) => A.map((row) => [0, 1, 2].map((j) =>
    row[0] * B[0][j] + row[1] * B[1][j] + row[2] * B[2][j]));
  const rotX = (a) => [[1, 0, 0], [0, Math.cos(a), -Math.sin(a)], [0, Math.sin(a), Math.cos(a)]];
  const rotY = (a) => [[Math.cos(a), 0, Math.sin(a)], [0, 1, 0], [-Math.sin(a), 0, Math.cos(a)]];
  const hexRgb = (h) => [1, 3, 5].map((i) => parseInt(h.slice(i, i + 2), 16));
  const mix = (a, b, t) => [0, 1, 2].map((i) => a[i] * (1 - t) + b[i] * t);

  // ------------------------------------------------------------------ the camera

  /** The orbit camera: view frame x right, y down, z forward (OpenCV's); a palm-frame point
   *  p is at R (p - target) + [0, 0, dist] in it. */
  function viewCamera(width, height) {
    let base = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]; // palm toward the viewer, fingers up
    const T = last && last.palm && last.palm.T_camera_palm;
    if (view.follow && T) base = [T[0].slice(0, 3), T[1].slice(0, 3), T[2].slice(0, 3)];
    const R = matmul(rotX(view.pitch), matmul(rotY(view.yaw), base));
    const f = (0.5 * Math.min(width, height)) / Math.tan(FOV / 2);
    const dist = (config.view_radius_mm / Math.sin(FOV / 2)) / view.zoom;
    const target = config.view_target_mm;
    // the eye in the palm frame: R^T ([0, 0, 0] - [0, 0, dist]) + target
    const eye = [target[0] - R[2][0] * dist, target[1] - R[2][1] * dist,
                 target[2] - R[2][2] * dist];
    return { R, f, cx: width / 2, cy: height / 2, dist, target, eye };
  }

  function project(cam, p) {
    const d = sub(p, cam.target);
    const x = dot(cam.R[0], d), y = dot(cam.R[1], d), z = dot(cam.R[2], d) + cam.dist;
    return [cam.cx + (cam.f * x) / z, cam.cy + (cam.f * y) / z, z];
  }

  // ------------------------------------------------------------------ the scene

  function digitRgb(status, rgb) {
    if (status === "lost") return LOST_RGB;
    if (status === "predicted") return mix(rgb, [200, 200, 200], 0.45);
    return rgb;
  }

  /** Capsules {a, b, r, rgb} and spheres {c, r, rgb} of the hand, palm frame, mm. */
  function buildScene(ev) {
    const skin = hexRgb(config.skin_rgb);
    const capsules = [], spheres = [];
    const fa = config.forearm;
    if (fa) capsules.push({ a: fa.a_mm, b: fa.b_mm, r: fa.radius_mm, rgb: skin });
    ev.digits.forEach((d, i) => {
      const joints = d.joints_palm_mm;
      if (!joints) return;
      const cd = config.digits[i];
      const status = d.status;
      const body = status === "lost" ? mix(skin, LOST_RGB, 0.7) : skin;
      const chain = [cd.anchor_palm_mm, ...joints];
      for (let k = 0; k + 1 < chain.length; k++) {
        if (len(sub(chain[k + 1], chain[k])) < 1e-6) continue;
        capsules.push({ a: chain[k], b: chain[k + 1], r: d.radius_mm, rgb: body });
      }
      spheres.push({ c: joints[3], r: d.cap_radius_mm,
                     rgb: digitRgb(status, hexRgb(cd.cap_rgb)) });
    });
    return { capsules, spheres, skin };
  }

  // ------------------------------------------------------------------ the renderer

  const off = document.createElement("canvas");
  let offCtx = null, image = null, depth = null, color32 = null;
  let supersample = 2; // lowered when frames take too long to draw
  let renderMean = null; // ms, running mean at the current supersampling

  // the frame being drawn: buffer size, pinhole, view rotation, eye and light (palm frame)
  let BW = 0, BH = 0, F = 1, CX = 0, CY = 0;
  let R00 = 1, R01 = 0, R02 = 0, R10 = 0, R11 = 1, R12 = 0, R20 = 0, R21 = 0, R22 = 1;
  let EX = 0, EY = 0, EZ = 0, LX = 0, LY = 0, LZ = 1;
  let NX = 0, NY = 0, NZ = 0; // the normal of the last hit

  function buffers(w, h) {
    if (!image || image.width !== w || image.height !== h) {
      off.width = w; off.height = h;
      offCtx = off.getContext("2d");
      image = offCtx.createImageData(w, h);
      depth = new Float32Array(w * h);
      color32 = new Uint32Array(image.data.buffer);
    }
    color32.fill((255 << 24) | (BG[2] << 16) | (BG[1] << 8) | BG[0]); // little-endian RGBA
    depth.fill(Infinity);
  }

  function setFrame(cam, w, h, light) {
    BW = w; BH = h; F = cam.f; CX = cam.cx; CY = cam.cy;
    [[R00, R01, R02], [R10, R11, R12], [R20, R21, R22]] = cam.R;
    [EX, EY, EZ] = cam.eye;
    [LX, LY, LZ] = light;
  }

  /** Screen box [x0, y0, x1, y1] holding the spheres of radius r around the points (palm
   *  frame): the box of their centres' projections grown by a bound on a sphere's image. */
  function screenBox(cam, points, r) {
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity, grow = 0;
    for (const p of points) {
      const [u, v, z] = project(cam, p);
      if (z - r < 1) return [0, 0, BW - 1, BH - 1];
      const off = Math.max(Math.abs(u - CX), Math.abs(v - CY)) / F;
      grow = Math.max(grow, ((F * r) / (z - r)) * (1 + off));
      x0 = Math.min(x0, u); x1 = Math.max(x1, u); y0 = Math.min(y0, v); y1 = Math.max(y1, v);
    }
    grow += 2;
    return [Math.max(0, Math.floor(x0 - grow)), Math.max(0, Math.floor(y0 - grow)),
            Math.min(BW - 1, Math.ceil(x1 + grow)), Math.min(BH - 1, Math.ceil(y1 + grow))];
  }

  /** Lambert from a head-light with a little back light and specular, darker toward the
   *  silhouette; writes pixel i. (dx, dy, dz) is the unit ray, (NX, NY, NZ) the normal. */
  function shade(i, dx, dy, dz, r, g, b) {
    const nl = NX * LX + NY * LY + NZ * LZ;
    const nv = -(NX * dx + NY * dy + NZ * dz);
    const diffuse = nl > 0 ? nl : -0.25 * nl;
    const hx = LX - dx, hy = LY - dy, hz = LZ - dz;
    const nh = (NX * hx + NY * hy + NZ * hz) / (Math.sqrt(hx * hx + hy * hy + hz * hz) || 1);
    const spec = nh > 0 ? 40 * Math.pow(nh, 40) : 0;
    const k = (0.32 + 0.68 * diffuse) * (0.72 + 0.28 * (nv > 0 ? nv : 0));
    const cr = Math.min(255, r * k + spec), cg = Math.min(255, g * k + spec),
      cb = Math.min(255, b * k + spec);
    color32[i] = (255 << 24) | ((cb & 255) << 16) | ((cg & 255) << 8) | (cr & 255);
  }

  /** A capsule's ray constants (eye fixed): a, b - a, radius and the terms of iq's
   *  closed-form capsule intersection. */
  function capsulePrep(a, b, ra) {
    const bax = b[0] - a[0], bay = b[1] - a[1], baz = b[2] - a[2];
    const oax = EX - a[0], oay = EY - a[1], oaz = EZ - a[2];
    const baba = bax * bax + bay * bay + baz * baz;
    const baoa = bax * oax + bay * oay + baz * oaz;
    const oaoa = oax * oax + oay * oay + oaz * oaz;
    const obx = EX - b[0], oby = EY - b[1], obz = EZ - b[2];
    return Float64Array.of(a[0], a[1], a[2], bax, bay, baz, oax, oay, oaz, baba, baoa,
      baba * oaoa - baoa * baoa - ra * ra * baba, obx, oby, obz, oaoa - ra * ra,
      obx * obx + oby * oby + obz * obz - ra * ra, ra);
  }

  /** Distance along the unit ray to the capsule C (capsulePrep), or -1; sets the normal. */
  function capsuleT(C, dx, dy, dz) {
    const bax = C[3], bay = C[4], baz = C[5], oax = C[6], oay = C[7], oaz = C[8];
    const baba = C[9], baoa = C[10];
    const bard = bax * dx + bay * dy + baz * dz;
    const rdoa = dx * oax + dy * oay + dz * oaz;
    const qa = baba - bard * bard;
    const qb = baba * rdoa - baoa * bard;
    let h = qb * qb - qa * C[11];
    if (h < 0) return -1;
    let t = -1;
    let y = 0;
    if (qa > 1e-9) {
      t = (-qb - Math.sqrt(h)) / qa;
      y = baoa + t * bard;
    } else {
      y = baoa > baba / 2 ? baba : 0; // along the axis: the nearer end
    }
    if (!(qa > 1e-9 && y > 0 && y < baba)) {
      let bq, c;
      if (y > 0) { bq = dx * C[12] + dy * C[13] + dz * C[14]; c = C[16]; }
      else { bq = rdoa; c = C[15]; }
      h = bq * bq - c;
      if (h <= 0) return -1;
      t = -bq - Math.sqrt(h);
    }
    if (t <= 0) return -1;
    const px = EX + t * dx - C[0], py = EY + t * dy - C[1], pz = EZ + t * dz - C[2];
    let s = (px * bax + py * bay + pz * baz) / baba;
    s = s < 0 ? 0 : s > 1 ? 1 : s;
    const ir = 1 / C[17];
    NX = (px - s * bax) * ir; NY = (py - s * bay) * ir; NZ = (pz - s * baz) * ir;
    return t;
  }

  function castCapsule(cam, c) {
    const [x0, y0, x1, y1] = screenBox(cam, [c.a, c.b], c.r);
    const C = capsulePrep(c.a, c.b, c.r);
    const [r, g, b] = c.rgb;
    for (let y = y0; y <= y1; y++) {
      const vy = (y + 0.5 - CY) / F;
      const ax = R10 * vy + R20, ay = R11 * vy + R21, az = R12 * vy + R22;
      for (let x = x0; x <= x1; x++) {
        const vx = (x + 0.5 - CX) / F;
        let dx = R00 * vx + ax, dy = R01 * vx + ay, dz = R02 * vx + az;
        const il = 1 / Math.sqrt(dx * dx + dy * dy + dz * dz);
        dx *= il; dy *= il; dz *= il;
        const t = capsuleT(C, dx, dy, dz);
        const i = y * BW + x;
        if (t > 0 && t < depth[i]) { depth[i] = t; shade(i, dx, dy, dz, r, g, b); }
      }
    }
  }

  function castSphere(cam, s) {
    const [x0, y0, x1, y1] = screenBox(cam, [s.c], s.r);
    const ox = EX - s.c[0], oy = EY - s.c[1], oz = EZ - s.c[2], ir = 1 / s.r;
    const cc = ox * ox + oy * oy + oz * oz - s.r * s.r;
    const [r, g, b] = s.rgb;
    for (let y = y0; y <= y1; y++) {
      const vy = (y + 0.5 - CY) / F;
      const ax = R10 * vy + R20, ay = R11 * vy + R21, az = R12 * vy + R22;
      for (let x = x0; x <= x1; x++) {
        const vx = (x + 0.5 - CX) / F;
        let dx = R00 * vx + ax, dy = R01 * vx + ay, dz = R02 * vx + az;
        const il = 1 / Math.sqrt(dx * dx + dy * dy + dz * dz);
        dx *= il; dy *= il; dz *= il;
        const bq = ox * dx + oy * dy + oz * dz;
        const h = bq * bq - cc;
        if (h <= 0) continue;
        const t = -bq - Math.sqrt(h);
        const i = y * BW + x;
        if (t > 0 && t < depth[i]) {
          depth[i] = t;
          NX = (ox + t * dx) * ir; NY = (oy + t * dy) * ir; NZ = (oz + t * dz) * ir;
          shade(i, dx, dy, dz, r, g, b);
        }
      }
    }
  }

  /** The palm: the points within rim of the rectangle |x| <= hw, y0 <= y <= y1 on the plane
   *  z = -rim (a flat box between z = -2 rim and 0 and a capsule along each edge, as the
   *  renderer builds it), with the marker printed on its face z = 0. */
  function castSlab(cam, skin) {
    const p = config.palm, hw = p.half_width_mm, ya = p.y_range_mm[0], yb = p.y_range_mm[1];
    const rim = p.rim_mm, zm = -rim;
    const corners = [[-hw, ya, zm], [hw, ya, zm], [hw, yb, zm], [-hw, yb, zm]];
    const hull = [];
    for (const c of corners) for (const z of [0, -2 * rim]) {
      hull.push([c[0] + Math.sign(c[0]) * rim, c[1] + (c[1] === ya ? -rim : rim), z]);
    }
    const [x0, y0, x1, y1] = screenBox(cam, hull, 0);
    const edges = corners.map((c, k) => capsulePrep(c, corners[(k + 1) % 4], rim));
    const half = config.marker_size_mm / 2, paper = half * 1.5, inner = half * 0.42;
    const [sr, sg, sb] = skin;
    const bx = hw + rim, byLo = ya - rim, byHi = yb + rim;
    for (let y = y0; y <= y1; y++) {
      const vy = (y + 0.5 - CY) / F;
      const ax = R10 * vy + R20, ay = R11 * vy + R21, az = R12 * vy + R22;
      for (let x = x0; x <= x1; x++) {
        const vx = (x + 0.5 - CX) / F;
        let dx = R00 * vx + ax, dy = R01 * vx + ay, dz = R02 * vx + az;
        const il = 1 / Math.sqrt(dx * dx + dy * dy + dz * dz);
        dx *= il; dy *= il; dz *= il;
        // where the ray crosses the planes of the two flat faces; the nearer crossing, if
        // it lies on its face, is the hit: nothing of the slab is in front of a flat face
        let t = -1, face = false, hx = 0, hy = 0;
        if (Math.abs(dz) > 1e-9) {
          const ta = -EZ / dz, tb = (-2 * rim - EZ) / dz;
          if (ta <= 0 && tb <= 0) continue;
          const xa = EX + ta * dx, ya2 = EY + ta * dy, xb = EX + tb * dx, yb2 = EY + tb * dy;
          if ((xa < -bx && xb < -bx) || (xa > bx && xb > bx) ||
              (ya2 < byLo && yb2 < byLo) || (ya2 > byHi && yb2 > byHi)) continue;
          const top = ta < tb;
          const tn = top ? ta : tb;
          hx = top ? xa : xb; hy = top ? ya2 : yb2;
          if (tn > 0 && Math.abs(hx) <= hw && hy >= ya && hy <= yb) {
            t = tn; face = top; NX = 0; NY = 0; NZ = top ? 1 : -1;
          }
        }
        if (t < 0) {
          let bnx = 0, bny = 0, bnz = 0;
          for (let k = 0; k < 4; k++) {
            const te = capsuleT(edges[k], dx, dy, dz);
            if (te > 0 && (t < 0 || te < t)) { t = te; bnx = NX; bny = NY; bnz = NZ; }
          }
          if (t < 0) continue;
          NX = bnx; NY = bny; NZ = bnz;
        }
        const i = y * BW + x;
        if (t >= depth[i]) continue;
        depth[i] = t;
        let r = sr, g = sg, b = sb;
        if (face) {
          const qx = Math.abs(hx), qy = Math.abs(hy);
          if (qx <= half && qy <= half) {
            // the printed marker: black, with a white mark that shows which way is up
            const white = qx <= inner && qy <= inner && !(hx < 0 && hy > inner * 0.3);
            r = g = b = white ? 236 : 22;
          } else if (qx <= paper && qy <= paper) {
            r = 238; g = 238; b = 232;
          }
        }
        shade(i, dx, dy, dz, r, g, b);
      }
    }
  }

  function render() {
    const canvas = $("hand");
    const dpr = window.devicePixelRatio || 1;
    const W = Math.max(1, Math.round(canvas.clientWidth * dpr));
    const H = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== W || canvas.height !== H) { canvas.width = W; canvas.height = H; }
    const ctx = canvas.getContext("2d");
    const t0 = performance.now();
    if (!config || !last) {
      ctx.fillStyle = `rgb(${BG})`;
      ctx.fillRect(0, 0, W, H);
      ctx.fillStyle = "#8b95a5";
      ctx.font = `${14 * dpr}px system-ui, sans-serif`;
      ctx.textAlign = "center";
      ctx.fillText("waiting for the first frame…", W / 2, H / 2);
      return;
    }
    const ss = dpr > 1.5 ? 1 : supersample;
    const w = W * ss, h = H * ss;
    buffers(w, h);
    const cam = viewCamera(w, h);
    // a head-light from above left of the viewer, turned into the palm frame
    const lv = normalize([-0.55, -0.65, -0.52]);
    const R = cam.R;
    setFrame(cam, w, h, [0, 1, 2].map((j) => R[0][j] * lv[0] + R[1][j] * lv[1] + R[2][j] * lv[2]));
    const scene = buildScene(last);
    castSlab(cam, scene.skin);
    for (const c of scene.capsules) castCapsule(cam, c);
    for (const s of scene.spheres) castSphere(cam, s);
    offCtx.putImageData(image, 0, 0);
    ctx.imageSmoothingEnabled = true;
    ctx.imageSmoothingQuality = "high";
    ctx.drawImage(off, 0, 0, W, H);
    drawAxes(ctx, cam, dpr);
    drawn = { seq: last.seq, joints: last.digits.map((d) => d.joints_palm_mm &&
      d.joints_palm_mm.map((p) => { const q = project(cam, p); return [q[0] / ss, q[1] / ss]; })) };
    const ms = performance.now() - t0;
    // keep the view responsive on a slow computer: supersample only while it is cheap
    // (judged on a running mean, past the first frames' compilation)
    if (api.draws >= 3) {
      renderMean = renderMean === null ? ms : 0.8 * renderMean + 0.2 * ms;
      if ((ss === 2 && renderMean > 35) || (ss === 1 && dpr <= 1.5 && renderMean < 7)) {
        supersample = 3 - ss;
        renderMean = null;
      }
    }
    api.drawnSeq = last.seq;
    api.draws += 1;
    api.renderMs = ms;
    api.supersample = ss;
    canvas.dataset.drawnSeq = String(last.seq);
  }

  function drawAxes(ctx, cam, dpr) {
    // the palm frame's axes (x red, y green, z blue), as the overlay draws the marker's
    const o = [24 * dpr + 26 * dpr, ctx.canvas.height - 50 * dpr];
    const L = 26 * dpr;
    const cols = ["#e5534b", "#3ecf6e", "#4a8fe7"];
    ctx.lineWidth = 2 * dpr;
    ctx.font = `${11 * dpr}px system-ui, sans-serif`;
    ctx.textAlign = "center";
    [[1, 0, 0], [0, 1, 0], [0, 0, 1]].forEach((ax, k) => {
      const vx = dot(cam.R[0], ax), vy = dot(cam.R[1], ax);
      ctx.strokeStyle = ctx.fillStyle = cols[k];
      ctx.beginPath();
      ctx.moveTo(o[0], o[1]);
      ctx.lineTo(o[0] + vx * L, o[1] + vy * L);
      ctx.stroke();
      ctx.fillText("xyz"[k], o[0] + vx * (L + 9 * dpr), o[1] + vy * (L + 9 * dpr) + 4 * dpr);
    });
  }

  // ------------------------------------------------------------------ the page

  function buildTable() {
    const body = document.querySelector("#digits tbody");
    body.textContent = "";
    config.digits.forEach((d) => {
      const tr = document.createElement("tr");
      tr.dataset.digit = d.name;
      tr.dataset.status = "";
      tr.innerHTML = `<td><span class="swatch" style="background:${d.cap_rgb}"></span>` +
        `${d.name}</td><td class="status" data-status="">–</td><td class="confidence">–</td>` +
        `<td class="joints">–</td>`;
      body.appendChild(tr);
    });
  }

  const fmt = (x, digits) => (x === null || x === undefined ? "–" : Number(x).toFixed(digits));

  function updatePage(ev) {
    document.body.dataset.frames = String(api.frames);
    document.body.dataset.palm = ev.palm.status;
    $("frame").textContent = String(ev.frame);
    $("fps").textContent = fmt(ev.fps, 1);
    $("latency").textContent = fmt(ev.latency_ms, 1);
    const palm = $("palm-status");
    palm.textContent = ev.palm.status;
    palm.dataset.status = ev.palm.status;
    ev.digits.forEach((d, i) => {
      const tr = document.querySelector(`#digits tr[data-digit="${d.name}"]`);
      if (!tr) return;
      tr.dataset.status = d.status;
      const st = tr.querySelector(".status");
      st.textContent = d.status;
      st.dataset.status = d.status;
      tr.querySelector(".confidence").textContent = fmt(d.confidence, 2);
      const names = config.digits[i].joint_names;
      tr.querySelector(".joints").textContent = names.map((n) =>
        `${n} ${fmt(d.joints_deg[n], 0)}`).join("  ");
    });
    if (ev.image && !videoStarted) {
      videoStarted = true;
      $("video").src = "video.mjpg";
      document.body.classList.remove("no-video");
    }
    const rp = ev.replay;
    document.body.classList.toggle("replay", !!rp);
    if (rp) {
      $("replay").hidden = false;
      $("play").textContent = rp.playing ? "pause" : "play";
      if (!seeking) $("seek").value = String(Math.round((1000 * rp.position) / Math.max(rp.frames - 1, 1)));
      $("replay-position").textContent = `frame ${rp.position + 1} / ${rp.frames}`;
    }
  }

  let seeking = false;
  // The server refuses a control request without this run's token (it is in the page, which
  // no other site can read): a page of another site cannot pause or seek our replay.
  const TOKEN = document.querySelector('meta[name="imageglove-token"]').content;
  function control(msg) {
    return fetch("control", { method: "POST",
                              headers: { "Content-Type": "application/json",
                                         "X-Imageglove-Token": TOKEN },
                              body: JSON.stringify(msg) }).catch(() => null);
  }
  $("play").addEventListener("click", () => {
    const playing = last && last.replay && last.replay.playing;
    control({ action: playing ? "pause" : "play" });
  });
  $("seek").addEventListener("input", (e) => {
    seeking = true;
    control({ action: "seek", fraction: Number(e.target.value) / 1000 });
  });
  $("seek").addEventListener("change", () => { seeking = false; });

  // orbit: drag turns, wheel zooms, double-click resets
  const canvas = $("hand");
  let dragging = null;
  canvas.addEventListener("pointerdown", (e) => {
    dragging = { x: e.clientX, y: e.clientY };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!dragging) return;
    view.yaw += (e.clientX - dragging.x) * 0.01;
    view.pitch = Math.max(-1.55, Math.min(1.55, view.pitch + (e.clientY - dragging.y) * 0.01));
    dragging = { x: e.clientX, y: e.clientY };
    dirty = true;
  });
  const endDrag = () => { dragging = null; };
  canvas.addEventListener("pointerup", endDrag);
  canvas.addEventListener("pointercancel", endDrag);
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    view.zoom = Math.max(0.3, Math.min(6, view.zoom * Math.exp(-e.deltaY * 0.0015)));
    dirty = true;
  }, { passive: false });
  function resetView() {
    Object.assign(view, DEFAULT_VIEW);
    if (view.follow) { view.yaw = 0; view.pitch = 0; }
    dirty = true;
  }
  canvas.addEventListener("dblclick", resetView);
  $("reset").addEventListener("click", resetView);
  $("follow").addEventListener("change", (e) => {
    view.follow = e.target.checked;
    resetView();
  });
  new ResizeObserver(() => { dirty = true; }).observe(canvas);

  function frameLoop() {
    if (dirty) { dirty = false; render(); }
    requestAnimationFrame(frameLoop);
  }

  function connect() {
    const es = new EventSource("events");
    es.onopen = () => {
      document.body.dataset.connection = "live";
      $("connection").textContent = "live";
    };
    es.onerror = () => {
      document.body.dataset.connection = "reconnecting";
      $("connection").textContent = "reconnecting…";
    };
    es.onmessage = (m) => {
      const ev = JSON.parse(m.data);
      last = ev;
      api.frames += 1;
      api.last = ev;
      updatePage(ev);
      dirty = true;
    };
  }

  fetch("config.json").then((r) => r.json()).then((cfg) => {
    config = cfg;
    api.config = cfg;
    if (cfg.title) { $("title").textContent = cfg.title; document.title = cfg.title; }
    buildTable();
    connect();
    requestAnimationFrame(frameLoop);
  });
})();
