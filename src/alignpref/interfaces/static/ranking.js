// Rankings: click the options (or press their number keys) best first; the last one left is ranked last.
// The order shows in a list whose entries can be dragged to reorder; Backspace starts over, Enter sends.
// The page renders the ranking buttons disabled: they come alive here, so no click lands before the script does.
const form = document.querySelector("form.ranking");
if (form) {
  const size = Number(form.dataset.size);
  const field = form.querySelector("input[name=ranking]");
  const list = form.querySelector("ol.ranking-order");
  const send = form.querySelector("button.rank-send");
  const options = [...document.querySelectorAll("button.rank")];
  let order = [];
  let dragged = null;

  const entry = (option, place) => {
    const item = document.createElement("li");
    item.textContent = `Option ${option.dataset.label}`;
    item.draggable = true;
    item.addEventListener("dragstart", () => { dragged = place; });
    item.addEventListener("dragover", (event) => event.preventDefault());
    item.addEventListener("drop", (event) => {
      event.preventDefault();
      if (dragged === null || dragged === place) return;
      const [moved] = order.splice(dragged, 1);
      order.splice(place, 0, moved);
      dragged = null;
      render();
    });
    return item;
  };

  const render = () => {
    list.replaceChildren(...order.map(entry));
    options.forEach((option) => {
      const place = order.indexOf(option);
      option.disabled = place >= 0;
      option.setAttribute("aria-pressed", String(place >= 0));
      option.querySelector(".rank-place").textContent = place >= 0 ? `(#${place + 1})` : "";
    });
    const complete = order.length === size;
    field.value = complete ? order.map((option) => option.dataset.item).join(",") : "";
    send.disabled = !complete;
  };

  options.forEach((option) => option.addEventListener("click", () => {
    if (order.includes(option)) return;
    order.push(option);
    if (order.length === size - 1) order.push(options.find((other) => !order.includes(other)));
    render();
    if (order.length === size) send.focus();
  }));
  const clear = form.querySelector("button.rank-clear");
  clear.disabled = false;
  clear.addEventListener("click", () => {
    order = [];
    render();
    options[0].focus();
  });
  render();
}
