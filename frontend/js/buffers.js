// Double-buffered plots.  What is on screen lives in the front buffer; the next item is drawn
// into the hidden back buffer while the user looks at the current one, so showing it is a
// swap, not a redraw.  The grade page buffers one response (RESPONSE_DRAWING), the compare
// page a pair of them.

import { drawAll, inputsFigure, responseFigure } from "./plots.js";

/** How the grade page draws one response into a buffer: y1, y2 and (optionally) inputs. */
export const RESPONSE_DRAWING = {
  id: (item) => String(item.trajectory_id),
  key: (item, view) => `${item.trajectory_id}|${view.physical}|${view.inputs}`,
  async render(element, item, view) {
    const plot = (name) => element.querySelector(`[data-plot='${name}']`);
    const hasInputs = Array.isArray(item.series.u);
    plot("u").hidden = !(view.inputs && hasInputs);
    const pairs = [
      [plot("y1"), responseFigure(item, 1, { physical: view.physical })],
      [plot("y2"), responseFigure(item, 2, { physical: view.physical })],
    ];
    if (!plot("u").hidden) pairs.push([plot("u"), inputsFigure(item)]);
    await drawAll(pairs);
  },
};

export class PlotBuffers {
  /**
   * @param {HTMLElement[]} elements the two buffer containers (the first starts in front)
   * @param {{id: Function, key: Function, render: Function}} drawing what an item is called,
   *   what identifies one drawing of it (item and view), and how it is drawn into a buffer
   */
  constructor(elements, drawing = RESPONSE_DRAWING) {
    this.buffers = elements.map((element) => ({ element, key: "" }));
    this.drawing = drawing;
    this.front = 0;
  }

  get frontElement() {
    return this.buffers[this.front].element;
  }

  #key(item, view) {
    return item ? this.drawing.key(item, view) : "";
  }

  /** Draw `item` into buffer `index`; resolves once Plotly has drawn every plot. */
  async draw(index, item, view) {
    const buffer = this.buffers[index];
    buffer.key = "";
    const started = performance.now();
    await this.drawing.render(buffer.element, item, view);
    buffer.key = this.#key(item, view);
    // How long Plotly took to draw this item (what a swap saves the user).
    const ms = performance.now() - started;
    window.dispatchEvent(new CustomEvent("mpctune:drawn", { detail: { id: this.drawing.id(item), ms, ahead: index !== this.front } }));
  }

  /**
   * Put `item` on screen: swap when the back buffer already holds it, else draw the front.
   * Resolves true when it was a swap.
   */
  async show(item, view) {
    const back = 1 - this.front;
    if (this.buffers[back].key === this.#key(item, view)) {
      this.#swap();
      return true;
    }
    await this.draw(this.front, item, view);
    return false;
  }

  /** Draw the next item into the back buffer unless it is there already. */
  async prepare(item, view) {
    const back = 1 - this.front;
    if (!item || this.buffers[back].key === this.#key(item, view)) return;
    await this.draw(back, item, view);
    document.body.dataset.drawnAhead = this.drawing.id(item);
  }

  /** Forget what the back buffer holds (after a change of units or inputs). */
  invalidateBack() {
    this.buffers[1 - this.front].key = "";
    delete document.body.dataset.drawnAhead;
  }

  #swap() {
    delete document.body.dataset.drawnAhead;
    const old = this.buffers[this.front].element;
    this.front = 1 - this.front;
    const now = this.buffers[this.front].element;
    now.classList.replace("back", "front");
    now.removeAttribute("aria-hidden");
    old.classList.replace("front", "back");
    old.setAttribute("aria-hidden", "true");
  }

  setVisible(visible) {
    for (const b of this.buffers) b.element.hidden = !visible;
  }
}
