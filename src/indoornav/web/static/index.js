"use strict";
// The list of areas that have a floor plan (GET /api/areas).
(async function () {
  const ul = document.getElementById("areas");
  const none = document.getElementById("none");
  let doc;
  try {
    const r = await fetch("/api/areas");
    doc = await r.json();
    if (!r.ok) throw new Error(doc.error || r.statusText);
  } catch (e) {
    none.hidden = false;
    none.textContent = "could not list the areas: " + e.message;
    return;
  }
  document.getElementById("results").textContent = "results folder: " + doc.results;
  if (!doc.areas.length) {
    none.hidden = false;
    none.textContent = "no area has a floor plan yet (results/floorplans/<area>/floorplan.yaml): run the workflow first.";
  }
  for (const a of doc.areas) {
    const li = document.createElement("li");
    const link = document.createElement("a");
    link.href = a.url;
    link.className = "area-card";
    const img = document.createElement("img");
    img.src = a.preview;
    img.alt = "floor plan of " + a.area;
    const name = document.createElement("div");
    name.className = "area-name";
    name.textContent = a.area;
    const info = document.createElement("div");
    info.className = "muted";
    info.textContent = (a.has_mesh ? "floor plan + mesh (views)" : "floor plan only (no views)") +
      (a.saved_paths ? " \u00b7 " + a.saved_paths + " saved path(s)" : "");
    link.append(img, name, info);
    li.append(link);
    ul.append(li);
  }
})();
