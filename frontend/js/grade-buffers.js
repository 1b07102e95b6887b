// Three plot buffers for the grade page: the response on screen (front), the next one drawn
// ahead (ahead), and the one just graded (behind).  Enter shows the ahead buffer; U (undo)
// right after a grade shows the behind buffer: both are swaps, not redraws.  The drawing of
// one response is RESPONSE_DRAWING, as for the two-buffer PlotBuffers.

import { RESPONSE_DRAWING } from "./buffers.js";

export class GradeBuffers {
  /** @param {HTMLElement[]} elements three buffer containers (the first starts in front) */
  constructor(elements, drawing = RESPONSE_DRAWING) {
    this.buffers = elements.map((element) => ({ element, key: "" }));
    this.drawing = drawing;
    this.front = 0;
    this.behind = 2; // last front: the response graded just before (for undo)
  }

  get frontElement() {
    return this.buffers[this.front].element;
  }

  #key(item, view) {
    return item ? this.drawing.key(item, view) : "";
  }

  /** The buffer drawn ahead into: neither the front nor the one just left. */
  #ahead() {
    return [0, 1, 2].find((i) => i !== this.front && i !== this.behind);
  }

  async draw(index, item, view) {
    const buffer = this.buffers[index];
    buffer.key = "";
    const started = performance.now();
    await this.drawing.render(buffer.element, item, view);
    buffer.key = this.#key(item, view);
    const ms = performance.now() - started;
    window.dispatchEvent(new CustomEvent("mpctune:drawn", { detail: { id: this.drawing.id(item), ms, ahead: index !== this.front } }));
  }

  /** Put `item` on screen: a swap when any hidden buffer holds it, else a draw of the front. */
  async show(item, view) {
    const key = this.#key(item, view);
    const hidden = [0, 1, 2].find((i) => i !== this.front && this.buffers[i].key === key && key);
    if (hidden !== undefined) {
      this.#swapTo(hidden);
      return true;
    }
    await this.draw(this.front, item, view);
    return false;
  }

  /** Draw the next item into the ahead buffer unless a hidden buffer has it already. */
  async prepare(item, view) {
    if (!item) return;
    const key = this.#key(item, view);
    if (![0, 1, 2].some((i) => i !== this.front && this.buffers[i].key === key)) {
      await this.draw(this.#ahead(), item, view);
    }
    document.body.dataset.drawnAhead = this.drawing.id(item);
  }

  /** Forget what the hidden buffers hold (after a change of units or inputs). */
  invalidateBack() {
    for (const [i, b] of this.buffers.entries()) if (i !== this.front) b.key = "";
    delete document.body.dataset.drawnAhead;
  }

  #swapTo(index) {
    delete document.body.dataset.drawnAhead;
    const old = this.buffers[this.front].element;
    this.behind = this.front;
    this.front = index;
    const now = this.buffers[index].element;
    now.classList.replace("back", "front");
    now.removeAttribute("aria-hidden");
    old.classList.replace("front", "back");
    old.setAttribute("aria-hidden", "true");
  }

  setVisible(visible) {
    for (const b of this.buffers) b.element.hidden = !visible;
  }
}
