// Drawing one map slice on a canvas: the colour scale (viridis, colour-blind safe), the zone ellipses on top,
// and the inverse mapping from a pixel back to the grid node under it, so hover reads the value drawn there.

// Viridis at nine evenly spaced stops (the published colormap's values); linear in between.
const VIRIDIS = [
  [68, 1, 84], [72, 40, 120], [62, 73, 137], [49, 104, 142], [38, 130, 142],
  [31, 158, 137], [53, 183, 121], [110, 206, 88], [253, 231, 37],
];

/** [r, g, b] for t in [0, 1] (clamped). */
export function colour(t) {
  const x = Math.min(1, Math.max(0, Number.isFinite(t) ? t : 0)) * (VIRIDIS.length - 1);
  const i = Math.min(VIRIDIS.length - 2, Math.floor(x));
  const f = x - i;
  return VIRIDIS[i].map((c, k) => Math.round(c + f * (VIRIDIS[i + 1][k] - c)));
}

/**
 * The layout of a slice on a canvas: one square cell per node, PE to the right, SE upwards (as the PNG renderer
 * and the seeds' figures draw it). header: the slice's JSON header (axes in degrees).
 */
export function layout(header, cellPx) {
  const pe = header.pe;
  const se = header.se;
  return {
    cellPx, pe, se,
    width: pe.count * cellPx,
    height: se.count * cellPx,
    /** Pixel centre of node (i, j). */
    centre(i, j) { return [(i + 0.5) * cellPx, (se.count - j - 0.5) * cellPx]; },
    /** Pixel of a pose in degrees (fractional). */
    pixel(peDeg, seDeg) {
      return [((peDeg - pe.start_deg) / pe.step_deg + 0.5) * cellPx, (se.count - (seDeg - se.start_deg) / se.step_deg - 0.5) * cellPx];
    },
    /** The node under pixel (x, y), or null outside the grid. */
    node(x, y) {
      const i = Math.floor(x / cellPx);
      const j = se.count - 1 - Math.floor(y / cellPx);
      if (i < 0 || j < 0 || i >= pe.count || j >= se.count) return null;
      return { i, j, pe_deg: pe.start_deg + i * pe.step_deg, se_deg: se.start_deg + j * se.step_deg };
    },
  };
}

/** Paints values ([PE][SE] C order) with the scale lo … hi. */
export function paintHeatmap(canvas, lay, values, lo, hi) {
  canvas.width = lay.width;
  canvas.height = lay.height;
  const g = canvas.getContext('2d');
  const img = g.createImageData(lay.width, lay.height);
  const span = hi > lo ? hi - lo : 1;
  const { cellPx } = lay;
  for (let i = 0; i < lay.pe.count; i++) {
    for (let j = 0; j < lay.se.count; j++) {
      const [r, gr, b] = colour((values[i * lay.se.count + j] - lo) / span);
      const x0 = i * cellPx;
      const y0 = (lay.se.count - 1 - j) * cellPx;
      for (let y = y0; y < y0 + cellPx; y++) {
        let p = (y * lay.width + x0) * 4;
        for (let x = 0; x < cellPx; x++, p += 4) {
          img.data[p] = r; img.data[p + 1] = gr; img.data[p + 2] = b; img.data[p + 3] = 255;
        }
      }
    }
  }
  g.putImageData(img, 0, 0);
}

/** Outlines each zone ellipse (degrees; angle from +PE towards +SE) black under white, visible on every colour. */
export function paintZones(canvas, lay, zones) {
  const g = canvas.getContext('2d');
  const sx = lay.cellPx / lay.pe.step_deg;
  const sy = lay.cellPx / lay.se.step_deg;
  for (const z of zones) {
    const e = z.ellipse;
    const [cx, cy] = lay.pixel(e.centre_pe_deg, e.centre_se_deg);
    const a = (e.angle_deg * Math.PI) / 180;
    g.save();
    g.beginPath();
    // The ellipse in degree space mapped to pixels (SE upwards): sample its contour.
    for (let k = 0; k <= 96; k++) {
      const t = (2 * Math.PI * k) / 96;
      const u = e.semi_axis_a_deg * Math.cos(t);
      const v = e.semi_axis_b_deg * Math.sin(t);
      const x = cx + sx * (u * Math.cos(a) - v * Math.sin(a));
      const y = cy - sy * (u * Math.sin(a) + v * Math.cos(a));
      if (k === 0) g.moveTo(x, y); else g.lineTo(x, y);
    }
    g.lineWidth = 4; g.strokeStyle = '#000'; g.stroke();
    g.lineWidth = 2; g.strokeStyle = '#fff'; g.stroke();
    g.restore();
  }
}

/** The legend bar: the scale from lo (left) to hi (right). */
export function paintLegend(canvas, width, height) {
  canvas.width = width;
  canvas.height = height;
  const g = canvas.getContext('2d');
  for (let x = 0; x < width; x++) {
    const [r, gr, b] = colour(x / Math.max(1, width - 1));
    g.fillStyle = `rgb(${r},${gr},${b})`;
    g.fillRect(x, 0, 1, height);
  }
}
