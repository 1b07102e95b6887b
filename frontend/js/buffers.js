// Double-buffered response plots for the grade page.  The response on screen lives in the
// front buffer; the next queued response is drawn into the hidden back buffer while the
// calibrator looks at the current one, so showing it is a swap, not a redraw.

import { drawAll, inputsFigure, responseFigure } from "./plots.js";

/** Identity of a drawing: which trajectory, in which units, with or without inputs. */
function drawingKey(item, view) {
  return item ? `${item.trajectory_id}|${view.physical}|${view.inputs}` : "";
}

export class PlotBuffers {
  /** @param {HTMLElement[]} elements the two buffer containers (the first starts in front) */
  constructor(elements) {
    this.buffers = elements.map((element) => ({ element, key: "" }));
    this.front = 0;
  }

  get frontElement() {
    return this.buffers[this.front].element;
  }

  /** Draw `item` into buffer `index`; resolves once Plotly has drawn every plot. */
  async draw(index, item, view) {
    const buffer = this.buffers[index];
    buffer.key = "";
    const plot = (name) => buffer.element.querySelector(`[data-plot='${name}']`);
    const hasInputs = Array.isArray(item.series.u);
    plot("u").hidden = !(view.inputs && hasInputs);
    const pairs = [
      [plot("y1"), responseFigure(item, 1, { physical: view.physical })],
      [plot("y2"), responseFigure(item, 2, { physical: view.physical })],
    ];
    if (!plot("u").hidden) pairs.push([plot("u"), inputsFigure(item)]);
    const started = performance.now();
    await drawAll(pairs);
    buffer.key = drawingKey(item, view);
    // How long Plotly took to draw this response (what a swap saves the calibrator).
    const ms = performance.now() - started;
    window.dispatchEvent(new CustomEvent("mpctune:drawn", { detail: { trajectoryId: item.trajectory_id, ms, ahead: index !== this.front } }));
  }

  /**
   * Put `item` on screen: swap when the back buffer already holds it, else draw the front.
   * Resolves true when it was a swap.
   */
  async show(item, view) {
    const back = 1 - this.front;
    if (this.buffers[back].key === drawingKey(item, view)) {
      this.#swap();
      return true;
    }
    await this.draw(this.front, item, view);
    return false;
  }

  /** Draw the next item into the back buffer unless it is there already. */
  async prepare(item, view) {
    const back = 1 - this.front;
    if (!item || this.buffers[back].key === drawingKey(item, view)) return;
    await this.draw(back, item, view);
    document.body.dataset.drawnAhead = String(item.trajectory_id);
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
