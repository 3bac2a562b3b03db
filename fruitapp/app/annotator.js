// The Label tab's circle annotator (an anywidget): the frame, one circle per fruit.
//
// Circles are {x, y, r, state} in the frame's pixels; state "proposed" (the model's guess, dashed)
// or "label" (accepted or drawn by the user, solid). Only labels are saved.
//
// Mouse: click a circle to accept and select it; drag it to move it, drag its rim to resize it;
// click (or drag) on empty ground to add one; right-click a circle to delete it.
// Keys (with the pointer over the frame, or after clicking it): A accept all, Delete / Backspace
// delete the selected circle, [ and ] shrink / grow it, N or Right next frame, P or Left previous,
// S save, Escape deselect.

const SVG_NS = "http://www.w3.org/2000/svg";
const RIM = 0.65; // a press beyond this share of the radius resizes instead of moving

function render({ model, el }) {
  const box = document.createElement("div");
  box.className = "fruitapp-annotator";
  box.tabIndex = 0;
  box.style.outline = "none";
  box.style.userSelect = "none";
  const svg = document.createElementNS(SVG_NS, "svg");
  svg.style.display = "block";
  svg.style.cursor = "crosshair";
  svg.style.background = "#222";
  const image = document.createElementNS(SVG_NS, "image");
  svg.appendChild(image);
  const layer = document.createElementNS(SVG_NS, "g");
  svg.appendChild(layer);
  box.appendChild(svg);
  el.appendChild(box);

  let circles = [];
  let selected = -1;
  let drag = null; // {mode: "move" | "resize" | "new", index, dx, dy, x0, y0, moved}

  function size() {
    const w = model.get("natural_width") || 1, h = model.get("natural_height") || 1;
    const shown = model.get("display_width") || 900;
    svg.setAttribute("viewBox", `0 0 ${w} ${h}`);
    svg.setAttribute("width", shown);
    svg.setAttribute("height", Math.round((shown * h) / w));
    image.setAttribute("width", w);
    image.setAttribute("height", h);
    return w / shown; // frame pixels per screen pixel
  }

  function point(event) {
    const p = svg.createSVGPoint();
    p.x = event.clientX;
    p.y = event.clientY;
    const q = p.matrixTransform(svg.getScreenCTM().inverse());
    return { x: q.x, y: q.y };
  }

  function draw() {
    const unit = size();
    layer.replaceChildren();
    circles.forEach((c, i) => {
      const e = document.createElementNS(SVG_NS, "circle");
      e.setAttribute("cx", c.x);
      e.setAttribute("cy", c.y);
      e.setAttribute("r", Math.max(c.r, 1));
      e.setAttribute("fill", i === selected ? "rgba(255,0,255,0.15)" : "rgba(0,0,0,0)");
      e.setAttribute("stroke", i === selected ? "#ff40ff" : c.state === "label" ? "#00e5ff" : "#ffd400");
      e.setAttribute("stroke-width", (i === selected ? 3 : 2) * unit);
      if (c.state !== "label") e.setAttribute("stroke-dasharray", `${5 * unit} ${3 * unit}`);
      e.setAttribute("class", `fruitapp-circle ${c.state}${i === selected ? " selected" : ""}`);
      e.dataset.index = String(i);
      e.style.cursor = "move";
      layer.appendChild(e);
    });
  }

  function load() {
    circles = (model.get("circles") || []).map((c) => ({ ...c }));
    selected = Math.min(model.get("selected"), circles.length - 1);
    draw();
  }

  function commit() {
    // "selected" first: setting "circles" fires change:circles here too, and load() reads it back
    model.set("selected", selected);
    model.set("circles", circles.map((c) => ({ ...c })));
    model.save_changes();
  }

  function hit(p) {
    // the smallest circle under the pointer (nested fruit: the front one is usually the smaller)
    let best = -1;
    circles.forEach((c, i) => {
      const d = Math.hypot(p.x - c.x, p.y - c.y);
      if (d <= c.r * 1.1 && (best < 0 || c.r < circles[best].r)) best = i;
    });
    return best;
  }

  svg.addEventListener("contextmenu", (event) => {
    event.preventDefault();
    const i = hit(point(event));
    if (i >= 0) {
      circles.splice(i, 1);
      selected = -1;
      draw();
      commit();
    }
  });

  svg.addEventListener("pointerdown", (event) => {
    if (event.button !== 0) return;
    box.focus();
    const p = point(event);
    const i = hit(p);
    if (i >= 0) {
      const c = circles[i];
      const d = Math.hypot(p.x - c.x, p.y - c.y);
      selected = i;
      c.state = "label";
      drag = { mode: d > c.r * RIM ? "resize" : "move", index: i, dx: c.x - p.x, dy: c.y - p.y, moved: false };
    } else {
      const r = model.get("default_r") || 12;
      circles.push({ x: p.x, y: p.y, r: r, state: "label" });
      selected = circles.length - 1;
      drag = { mode: "new", index: selected, x0: p.x, y0: p.y, moved: false };
    }
    svg.setPointerCapture(event.pointerId);
    draw();
  });

  svg.addEventListener("pointermove", (event) => {
    if (!drag) return;
    const p = point(event);
    const c = circles[drag.index];
    const unit = size();
    if (drag.mode === "move") {
      c.x = p.x + drag.dx;
      c.y = p.y + drag.dy;
    } else if (drag.mode === "resize") {
      c.r = Math.max(2, Math.hypot(p.x - c.x, p.y - c.y));
    } else {
      const d = Math.hypot(p.x - drag.x0, p.y - drag.y0);
      if (d > 4 * unit) c.r = Math.max(2, d); // a plain click keeps the usual radius
    }
    drag.moved = true;
    draw();
  });

  function endDrag() {
    if (!drag) return;
    const c = circles[drag.index];
    const w = model.get("natural_width"), h = model.get("natural_height");
    c.x = Math.min(Math.max(c.x, 0), w);
    c.y = Math.min(Math.max(c.y, 0), h);
    if (drag.mode !== "move" && drag.moved) model.set("default_r", c.r); // the next click draws this size
    drag = null;
    draw();
    commit();
  }
  svg.addEventListener("pointerup", endDrag);
  svg.addEventListener("pointercancel", endDrag);
  box.addEventListener("mouseenter", () => box.focus({ preventScroll: true }));

  box.addEventListener("keydown", (event) => {
    const key = event.key;
    let handled = true;
    if (key === "a" || key === "A") {
      circles.forEach((c) => (c.state = "label"));
      commit();
    } else if ((key === "Delete" || key === "Backspace") && selected >= 0) {
      circles.splice(selected, 1);
      selected = -1;
      commit();
    } else if ((key === "[" || key === "]") && selected >= 0) {
      const c = circles[selected];
      c.r = Math.max(2, c.r * (key === "]" ? 1.1 : 1 / 1.1));
      c.state = "label";
      commit();
    } else if (key === "Escape") {
      selected = -1;
    } else if (key === "n" || key === "N" || key === "ArrowRight") {
      model.send({ event: "next" });
    } else if (key === "p" || key === "P" || key === "ArrowLeft") {
      model.send({ event: "previous" });
    } else if (key === "s" || key === "S") {
      model.send({ event: "save" });
    } else {
      handled = false;
    }
    if (handled) {
      event.preventDefault();
      event.stopPropagation();
      draw();
    }
  });

  model.on("change:image", () => image.setAttribute("href", model.get("image")));
  model.on("change:circles", load);
  model.on("change:selected", () => { selected = model.get("selected"); draw(); });
  model.on("change:display_width", draw);
  model.on("change:natural_width", draw);
  image.setAttribute("href", model.get("image"));
  load();
}

export default { render };
