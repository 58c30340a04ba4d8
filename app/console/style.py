"""What the console changes in viser's page: bigger slider handles, and number boxes that keep
their last valid value.

viser 1.1.1's theme has no setting for either (``configure_theme`` takes colours, widths and
the title bar only), and its client is a prebuilt bundle. An HTML element of the panel
(``gui.add_html``) can hold a ``<style>`` sheet, which the browser applies to the whole page;
the sheet makes the slider handles 14 x 20 px instead of viser's 8 x 12 px (inline styles, so
``!important``).

A slider's number box ignores what is not a number ("abc") but then stays blank, although the
slider keeps its value. A small script (``SCRIPT``; app/console/access.py serves it as a file
of the console and adds a ``<script src>`` for it to viser's page, whose policy forbids inline
scripts and event handlers) remembers each number box's last valid text; when the box is left
(or Enter is pressed) holding anything else, it puts that text back, as typing it would (so the
server is sent the same value, which changes nothing), and shows for a few seconds why: "abc is
not a number: kept 120".
"""

from __future__ import annotations

import viser

HANDLE_PX = (14, 20)  # width, height of a slider's handle

CSS = f"""
.mantine-Slider-thumb {{
  width: {HANDLE_PX[0]}px !important;
  height: {HANDLE_PX[1]}px !important;
  border-radius: 3px !important;
  cursor: grab;
}}
.cp-number-note {{
  position: fixed; z-index: 10000; padding: 2px 6px; border-radius: 4px;
  background: #c92a2a; color: white; font: 12px sans-serif; pointer-events: none;
}}
"""

BOX = "input.mantine-NumberInput-input"
NOTE_MS = 3000

SCRIPT = f"""
(function () {{
  if (window.cpNumberBoxes) return;
  window.cpNumberBoxes = true;
  var last = new WeakMap();
  function valid(text) {{ return text.trim() !== '' && isFinite(Number(text)); }}
  function isBox(el) {{ return el && el.matches && el.matches('{BOX}'); }}
  function remember(e) {{ if (isBox(e.target) && valid(e.target.value))
    last.set(e.target, e.target.value); }}
  function note(el, text) {{
    var box = el.getBoundingClientRect(), div = document.createElement('div');
    div.className = 'cp-number-note';
    div.textContent = text;
    div.style.left = Math.max(0, box.right - 220) + 'px';
    div.style.top = (box.bottom + 4) + 'px';
    document.body.appendChild(div);
    setTimeout(function () {{ div.remove(); }}, {NOTE_MS});
  }}
  function restore(el) {{
    if (!isBox(el) || valid(el.value) || !last.has(el)) return;
    var typed = el.value.trim(), kept = last.get(el);
    var setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set;
    setter.call(el, kept);
    el.dispatchEvent(new Event('input', {{ bubbles: true }}));
    note(el, (typed === '' ? 'empty' : '"' + typed + '"') + ' is not a number: kept ' + kept);
  }}
  document.addEventListener('focusin', remember, true);
  document.addEventListener('input', remember, true);
  document.addEventListener('focusout', function (e) {{ restore(e.target); }}, true);
  document.addEventListener('keydown', function (e) {{
    if (e.key === 'Enter') restore(e.target); }}, true);
}})();
"""


def page_extras() -> str:
    """The HTML element: the style sheet (the script is not HTML: see above)."""
    return f"<style>{CSS}</style>"


def add_page_extras(server: viser.ViserServer) -> viser.GuiHtmlHandle:
    """Add the style sheet at the bottom of the panel (it shows nothing)."""
    return server.gui.add_html(page_extras())
