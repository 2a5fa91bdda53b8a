// Keyboard shortcuts: a key presses the button whose data-key it is. Buttons are disabled once a form is sent.
document.addEventListener("keydown", (event) => {
  if (event.ctrlKey || event.metaKey || event.altKey || event.target.closest("input, textarea, select")) return;
  const button = document.querySelector(`button[data-key="${CSS.escape(event.key.toLowerCase())}"]:not([disabled])`);
  if (button) { event.preventDefault(); button.click(); }
});
document.addEventListener("submit", (event) => {
  if (event.target.closest("form.choose, form.undo")) {
    document.querySelectorAll("form.choose button, form.undo button, button.rank").forEach((b) => { b.disabled = true; });
  }
});
