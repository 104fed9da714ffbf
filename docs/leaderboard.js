// The script of leaderboard.html (the page links this file beside it): sortable tables, figure dialogs.
function cellValue(row, index) {
  const v = row.children[index].dataset.v;
  if (v === undefined) return row.children[index].textContent.trim().toLowerCase();
  return v === "" ? null : parseFloat(v);
}
function sortTable(th) {
  const table = th.closest("table");
  const index = Array.from(th.parentNode.children).indexOf(th);
  const dir = th.dataset.dir === "asc" ? "desc" : "asc";
  table.querySelectorAll("th").forEach(h => delete h.dataset.dir);
  th.dataset.dir = dir;
  const body = table.tBodies[0];
  const rows = Array.from(body.rows);
  rows.sort((a, b) => {
    const x = cellValue(a, index), y = cellValue(b, index);
    if (x === null && y === null) return 0;
    if (x === null) return 1;  // missing values last, whichever the direction
    if (y === null) return -1;
    const c = x < y ? -1 : x > y ? 1 : 0;
    return dir === "asc" ? c : -c;
  });
  rows.forEach(r => body.appendChild(r));
}
document.querySelectorAll("table.board th").forEach(th => th.addEventListener("click", () => sortTable(th)));
document.querySelectorAll("button.figs").forEach(b => b.addEventListener("click", () => {
  const d = document.getElementById(b.dataset.dialog);
  d.querySelectorAll("img[data-src]").forEach(img => { img.src = img.dataset.src; });
  d.showModal();
}));
document.querySelectorAll("dialog button.close").forEach(b => b.addEventListener("click", () => b.closest("dialog").close()));
