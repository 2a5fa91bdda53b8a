// Robot animations of a query: every option's animation starts at the same moment, so they play in sync.
// Each <img data-animation="URL"> is shown only once all of them are decoded; the replay button (key r)
// loads them again under a new address, which restarts them together. If one cannot be had, the
// animations are hidden and the notice beside them says so; the static views stay below.
(() => {
  const box = document.querySelector(".animations");
  if (!box) return;
  const images = Array.from(box.querySelectorAll("img[data-animation]"));
  const replay = document.querySelector("button.replay");
  const status = box.querySelector(".animation-status");
  let plays = 0;

  async function play() {
    const round = plays++;
    if (replay) replay.disabled = true;
    const loaded = images.map((image) => {
      const next = new Image();
      next.src = `${image.dataset.animation}?play=${round}`;
      return next.decode().then(() => next.src);
    });
    try {
      const sources = await Promise.all(loaded);
      images.forEach((image, index) => { image.src = sources[index]; });
      box.classList.add("playing");
      box.dataset.plays = String(round + 1);
      if (status) status.textContent = "";
      if (replay) replay.disabled = false;
    } catch (error) {
      box.classList.add("unavailable");
      if (status) status.textContent = "The robot's motion cannot be shown here; the paths are drawn below.";
    }
  }

  if (replay) replay.addEventListener("click", play);
  play();
})();
