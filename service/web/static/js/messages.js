/* What the page tells the operator: errors (beside their fields), and the status line. */
import { ApiError } from "./api.js";

export function showError(error) {
  const box = document.getElementById("error");
  box.textContent = error instanceof Error ? error.message : String(error);
  box.hidden = false;
  if (error instanceof ApiError) markFields(error.fields);
}

export function clearError() {
  document.getElementById("error").hidden = true;
  markFields({});
}

function markFields(fields) {
  document.querySelectorAll(".field-error").forEach((e) => e.remove());
  document.querySelectorAll("input.invalid").forEach((e) => e.classList.remove("invalid"));
  for (const [field, message] of Object.entries(fields)) {
    const input = document.querySelector(`[data-field="${CSS.escape(field)}"]`);
    if (!input) continue;
    input.classList.add("invalid");
    const note = document.createElement("span");
    note.className = "field-error";
    note.textContent = message;
    input.closest("label").after(note);
  }
}

export function setStatus(text) {
  document.getElementById("status").textContent = text;
}

export async function guarded(work) {
  try {
    clearError();
    await work();
  } catch (error) {
    showError(error);
    setStatus("");
  }
}
