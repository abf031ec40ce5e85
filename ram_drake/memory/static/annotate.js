// The annotation page of `ram-drake memory serve` (API in ram_drake/memory/serve.py).
// Pixels are (u, v): u right, v down, integers naming the clicked pixel of the decoded photo.
"use strict";

const $ = (id) => document.getElementById(id);
const SVG = "http://www.w3.org/2000/svg";

const state = {
  image: null,        // the decoded upload: {id, name, width, height}
  contact: null,      // [u, v]
  end: null,          // [u, v]
  maskUpload: null,   // a mask file's upload: {id, name, width, height}
  maskPainted: false, // the mask canvas was painted or erased since the photo (or mask file) came
  painting: null,     // while the pointer paints: the last [u, v] painted
};

function showStatus(text, kind) {
  const status = $("status");
  status.textContent = text;
  status.className = kind;
}

async function apiError(response) {
  try {
    return (await response.json()).error || response.statusText;
  } catch (_) {
    return `${response.status} ${response.statusText}`;
  }
}

async function upload(file, kind, name) {
  const response = await fetch(`/api/uploads?kind=${kind}`, {
    method: "POST",
    headers: { "Content-Type": "application/octet-stream", "X-File-Name": encodeURIComponent(name) },
    body: file,
  });
  if (!response.ok) throw new Error(await apiError(response));
  return response.json();
}

function loadImage(url) {
  return new Promise((resolve, reject) => {
    const image = new Image();
    image.onload = () => resolve(image);
    image.onerror = () => reject(new Error(`cannot display ${url}`));
    image.src = url;
  });
}

// ---- the photo ---------------------------------------------------------------------------------

async function takePhoto(file) {
  showStatus(`reading ${file.name} ...`, "");
  try {
    const decoded = await upload(file, "image", file.name);
    const picture = await loadImage(decoded.url);
    state.image = decoded;
    for (const id of ["photo", "mask", "marks"]) {
      $(id).width = decoded.width;
      $(id).height = decoded.height;
    }
    $("photo").getContext("2d").drawImage(picture, 0, 0);
    state.contact = state.end = state.maskUpload = null;
    state.maskPainted = false;
    $("mask-input").value = "";
    $("editor").hidden = false;
    drawMarks();
    showStatus(`${decoded.name}: ${decoded.width}x${decoded.height}; click the contact, then the end`, "ok");
  } catch (error) {
    showStatus(error.message, "error");
  }
}

const dropZone = $("drop-zone");
dropZone.addEventListener("dragover", (event) => {
  event.preventDefault();
  dropZone.classList.add("dragging");
});
dropZone.addEventListener("dragleave", () => dropZone.classList.remove("dragging"));
dropZone.addEventListener("drop", (event) => {
  event.preventDefault();
  dropZone.classList.remove("dragging");
  if (event.dataTransfer.files.length) takePhoto(event.dataTransfer.files[0]);
});
$("image-input").addEventListener("change", (event) => {
  if (event.target.files.length) takePhoto(event.target.files[0]);
});

// ---- clicks: contact, end, mask painting ----------------------------------------------------------

function pixelAt(event) {
  const canvas = $("marks");
  const box = canvas.getBoundingClientRect();
  const u = Math.floor(((event.clientX - box.left) * canvas.width) / box.width);
  const v = Math.floor(((event.clientY - box.top) * canvas.height) / box.height);
  return [Math.min(Math.max(u, 0), canvas.width - 1), Math.min(Math.max(v, 0), canvas.height - 1)];
}

function tool() {
  return document.querySelector("input[name=tool]:checked").value;
}

function drawMarks() {
  const canvas = $("marks");
  const context = canvas.getContext("2d");
  context.clearRect(0, 0, canvas.width, canvas.height);
  const scale = canvas.width / Math.max(canvas.getBoundingClientRect().width, 1);
  const dot = (uv, colour) => {
    context.fillStyle = colour;
    context.beginPath();
    context.arc(uv[0] + 0.5, uv[1] + 0.5, 4 * scale, 0, 2 * Math.PI);
    context.fill();
  };
  if (state.contact && state.end) {
    context.strokeStyle = "#00e5ff";
    context.lineWidth = 2 * scale;
    context.beginPath();
    context.moveTo(state.contact[0] + 0.5, state.contact[1] + 0.5);
    context.lineTo(state.end[0] + 0.5, state.end[1] + 0.5);
    context.stroke();
  }
  if (state.contact) dot(state.contact, "#ff1744");
  if (state.end) dot(state.end, "#00e5ff");
  const text = (uv) => (uv ? `(${uv[0]}, ${uv[1]})` : "none");
  $("contact-uv").textContent = text(state.contact);
  $("end-uv").textContent = text(state.end);
  let mask = "none (whole image)";
  if (state.maskPainted) mask = "painted";
  else if (state.maskUpload) {
    const m = state.maskUpload;
    mask = `file ${m.name} (${m.width}x${m.height})`;
  }
  $("mask-state").textContent = mask;
}

function paintAt(event) {
  // A stroke from the last painted pixel (round caps and a dot at the start): a fast drag leaves no gaps.
  const canvas = $("mask");
  const context = canvas.getContext("2d");
  const [u, v] = pixelAt(event);
  const [u0, v0] = state.painting || [u, v];
  const width = $("brush").value * (canvas.width / canvas.getBoundingClientRect().width);
  context.globalCompositeOperation = tool() === "erase" ? "destination-out" : "source-over";
  context.fillStyle = context.strokeStyle = "#ff0000";
  context.lineCap = "round";
  context.lineWidth = width;
  context.beginPath();
  context.arc(u + 0.5, v + 0.5, width / 2, 0, 2 * Math.PI);
  context.fill();
  context.beginPath();
  context.moveTo(u0 + 0.5, v0 + 0.5);
  context.lineTo(u + 0.5, v + 0.5);
  context.stroke();
  state.painting = [u, v];
  state.maskPainted = true;
}

const marks = $("marks");
marks.addEventListener("pointerdown", (event) => {
  if (!state.image) return;
  if (tool() === "points") {
    const uv = pixelAt(event);
    if (state.contact === null || state.end !== null) {
      state.contact = uv;
      state.end = null;
    } else {
      state.end = uv;
    }
  } else {
    marks.setPointerCapture(event.pointerId);
    paintAt(event);
  }
  drawMarks();
});
marks.addEventListener("pointermove", (event) => {
  if (state.painting) paintAt(event);
});
marks.addEventListener("pointerup", () => {
  if (state.painting) drawMarks();
  state.painting = null;
});

function clearMask() {
  const canvas = $("mask");
  canvas.getContext("2d").clearRect(0, 0, canvas.width, canvas.height);
  state.maskUpload = null;
  state.maskPainted = false;
  $("mask-input").value = "";
  drawMarks();
}
$("clear-mask").addEventListener("click", clearMask);

$("mask-input").addEventListener("change", async (event) => {
  if (!event.target.files.length || !state.image) return;
  const file = event.target.files[0];
  try {
    const decoded = await upload(file, "mask", file.name);
    clearMask();
    state.maskUpload = decoded;
    if (decoded.width === state.image.width && decoded.height === state.image.height) {
      // Shown as the start of the painted mask: object pixels red, the rest transparent.
      const picture = await loadImage(decoded.url);
      const context = $("mask").getContext("2d");
      context.globalCompositeOperation = "source-over";
      context.drawImage(picture, 0, 0);
      const pixels = context.getImageData(0, 0, decoded.width, decoded.height);
      for (let i = 0; i < pixels.data.length; i += 4) {
        const on = pixels.data[i] > 0;
        pixels.data.set(on ? [255, 0, 0, 255] : [0, 0, 0, 0], i);
      }
      context.putImageData(pixels, 0, 0);
    }
    drawMarks();
    showStatus(`mask ${decoded.name}: ${decoded.width}x${decoded.height}`, "ok");
  } catch (error) {
    showStatus(error.message, "error");
  }
});

function paintedMaskBlob() {
  const source = $("mask");
  const canvas = document.createElement("canvas");
  canvas.width = source.width;
  canvas.height = source.height;
  const context = canvas.getContext("2d");
  context.fillStyle = "#000000";
  context.fillRect(0, 0, canvas.width, canvas.height);
  context.drawImage(source, 0, 0);
  return new Promise((resolve) => canvas.toBlob(resolve, "image/png"));
}

// ---- saving ---------------------------------------------------------------------------------------

$("save-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  if (!state.image) {
    showStatus("drop a photo in first", "error");
    return;
  }
  $("save").disabled = true;
  try {
    let mask = state.maskUpload ? state.maskUpload.id : null;
    if (state.maskPainted) mask = (await upload(await paintedMaskBlob(), "mask", "painted mask")).id;
    const response = await fetch("/api/records", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({
        image: state.image.id,
        mask: mask,
        task: $("task").value,
        object_name: $("object").value,
        start: state.contact,
        end: state.end,
      }),
    });
    if (!response.ok) throw new Error(await apiError(response));
    const record = (await response.json()).record;
    showStatus(`saved ${record.id} (${record.task}, ${record.waypoints.length} waypoints)`, "ok");
    state.contact = state.end = null;
    drawMarks();
    await refreshRecords();
  } catch (error) {
    showStatus(error.message, "error");
  } finally {
    $("save").disabled = false;
  }
});

// ---- the records ----------------------------------------------------------------------------------

function recordCard(record) {
  const card = document.createElement("div");
  card.className = record.missing ? "record missing" : "record";
  card.dataset.id = record.id;
  const view = document.createElement("div");
  view.className = "view";
  const image = document.createElement("img");
  image.src = record.image_url;
  image.alt = record.task;
  image.loading = "lazy";
  const [width, height] = record.image_size;
  const svg = document.createElementNS(SVG, "svg");
  svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
  svg.setAttribute("preserveAspectRatio", "xMidYMid meet"); // letterboxed as the image (contain)
  const line = document.createElementNS(SVG, "polyline");
  line.setAttribute("points", record.waypoints.map(([u, v]) => `${u + 0.5},${v + 0.5}`).join(" "));
  line.setAttribute("fill", "none");
  line.setAttribute("stroke", "#00e5ff");
  line.setAttribute("stroke-width", "2");
  line.setAttribute("vector-effect", "non-scaling-stroke");
  const contact = document.createElementNS(SVG, "circle");
  contact.setAttribute("cx", record.waypoints[0][0] + 0.5);
  contact.setAttribute("cy", record.waypoints[0][1] + 0.5);
  contact.setAttribute("r", Math.max(width, height) / 60);
  contact.setAttribute("fill", "#ff1744");
  svg.append(line, contact);
  view.append(image, svg);
  const text = document.createElement("div");
  text.className = "text";
  const title = document.createElement("div");
  title.textContent = `${record.task} (${record.object_name})`;
  const detail = document.createElement("div");
  detail.className = "id";
  detail.textContent = `${record.id} · ${record.source} · ${record.waypoints.length} waypoints` +
    (record.missing ? " · files missing" : "");
  text.append(title, detail);
  card.append(view, text);
  return card;
}

function fillDatalist(id, values) {
  const list = $(id);
  list.replaceChildren(...[...new Set(values)].sort().map((value) => {
    const option = document.createElement("option");
    option.value = value;
    return option;
  }));
}

async function refreshRecords() {
  const response = await fetch("/api/records");
  if (!response.ok) {
    showStatus(await apiError(response), "error");
    return;
  }
  const data = await response.json();
  $("store-path").textContent = data.store;
  $("record-count").textContent = `(${data.records.length})`;
  $("record-list").replaceChildren(...data.records.slice().reverse().map(recordCard));
  fillDatalist("known-tasks", data.records.map((r) => r.task));
  fillDatalist("known-objects", data.records.map((r) => r.object_name));
}

refreshRecords();
