// Sign-in page: POST /api/auth/login (JSON), then on to where the user was going.

import { login } from "../auth.js";
import { h } from "../dom.js";
import { field } from "../forms.js";

export async function mount(root, ctx) {
  ctx.setTitle("Sign in");
  const message = ctx.takeLoginMessage();
  const error = h("p", { class: "error-box", id: "login-error", "data-testid": "login-error", role: "alert", hidden: true });
  const submit = h("button", { type: "submit", class: "primary", id: "login-submit", "data-testid": "login-submit" }, "Sign in");
  const form = h("form", { id: "login-form", "data-testid": "login-form", novalidate: true, class: "stack" },
    field("login", { name: "username", label: "User name", required: true, autocomplete: "username", maxlength: 64 }),
    field("login", { name: "password", label: "Password", type: "password", required: true, autocomplete: "current-password" }),
    error,
    h("div", { class: "actions" }, submit),
  );
  root.append(
    h("section", { class: "login card", "aria-labelledby": "login-title" },
      h("h1", { id: "login-title" }, "Sign in to WheelSim"),
      message ? h("p", { class: "notice", id: "login-notice", "data-testid": "login-notice", role: "status" }, message) : null,
      form,
      h("p", { class: "muted" }, "In an emergency press the rig's hardware stop button: the E-STOP on this screen needs a signed-in user."),
    ),
  );
  const username = form.querySelector("#login-username");
  const password = form.querySelector("#login-password");
  username.focus();
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    error.hidden = true;
    if (!username.value.trim() || !password.value) {
      error.textContent = "Enter your user name and password.";
      error.hidden = false;
      (username.value.trim() ? password : username).focus();
      return;
    }
    submit.disabled = true;
    submit.textContent = "Signing in…";
    try {
      await login(username.value.trim(), password.value);
      const next = ctx.query.get("next");
      ctx.navigate(next && next.startsWith("#/") && !next.startsWith("#/login") ? next : "#/schedule");
    } catch (err) {
      error.textContent = err.status === 401 ? "Wrong user name or password." : err.message;
      error.hidden = false;
      password.select();
      password.focus();
    } finally {
      submit.disabled = false;
      submit.textContent = "Sign in";
    }
  });
}
