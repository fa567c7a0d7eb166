#!/usr/bin/env bash
# Shared set-up for scripts/start and scripts/test: a project venv in .venv with every
# Python dependency pinned by constraints.txt. Works on a bare Debian machine with
# Python 3.11: if the venv module is missing (Debian splits it out) and we are root, it
# installs python3-venv with apt-get. Idempotent: a second run only checks.
# `setup.sh --browser` (scripts/test) also makes sure Debian's Chromium is there for the
# browser tests: apt-get installs it when missing and we are root (never a downloaded
# browser); otherwise one line says what to install, and it fails.
set -euo pipefail
cd "$(dirname "$0")/.."

PY="${PYTHON:-}"
if [ -z "$PY" ]; then
  for cand in python3.11 python3.12 python3.13 python3; do
    if command -v "$cand" >/dev/null 2>&1; then PY="$cand"; break; fi
  done
fi
if [ -z "$PY" ]; then
  echo "setup: no python3 found; install Python 3.11 or newer" >&2
  exit 1
fi
if ! "$PY" -c 'import sys; raise SystemExit(0 if sys.version_info >= (3, 11) else 1)'; then
  echo "setup: $PY is $("$PY" -V 2>&1); WheelSim needs Python 3.11 or newer" >&2
  exit 1
fi

apt_install() {
  if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing Debian packages: $*" >&2
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
  else
    echo "setup: please install the Debian packages: $* (needs root)" >&2
    exit 1
  fi
}

if [ ! -x .venv/bin/python ]; then
  if ! "$PY" -m venv .venv >/dev/null 2>&1; then
    rm -rf .venv
    ver=$("$PY" -c 'import sys; print(f"{sys.version_info.major}.{sys.version_info.minor}")')
    apt_install "python${ver}-venv" || apt_install python3-venv
    "$PY" -m venv .venv
  fi
fi

stamp=.venv/.wheelsim-installed
want=$(cat pyproject.toml constraints.txt 2>/dev/null | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "setup: installing WheelSim and its dependencies into .venv (pinned by constraints.txt)" >&2
  .venv/bin/python -m pip install -q --disable-pip-version-check --upgrade pip
  .venv/bin/python -m pip install -q --disable-pip-version-check -c constraints.txt -e '.[dev]' setuptools
  echo "$want" > "$stamp"
fi

# The compiled hot path (drivers/native.py): mypyc needs a C compiler and Python's headers.
# Without them WheelSim runs the same code interpreted, about 2.4x slower, and says so;
# WHEELSIM_NATIVE=require (CI) makes a missing build an error, =0 skips it.
if [ "${WHEELSIM_NATIVE:-}" != "0" ]; then
  headers=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
  if ! command -v cc >/dev/null 2>&1 || [ ! -f "$headers/Python.h" ]; then
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
      ver=$(.venv/bin/python -c 'import sys; print(f"{sys.version_info.major}.{sys.version_info.minor}")')
      apt_install gcc libc6-dev "python${ver}-dev" || apt_install gcc libc6-dev python3-dev \
        || echo "setup: could not install a C compiler and Python's headers" >&2
    fi
  fi
  if ! .venv/bin/python scripts/build_native.py --quiet; then
    if [ "${WHEELSIM_NATIVE:-}" = "require" ]; then
      echo "setup: WHEELSIM_NATIVE=require and the compiled hot path did not build" >&2
      exit 1
    fi
    echo "setup: running the engine interpreted (about 2.4x slower); see .native/build.log" >&2
  fi
fi

if [ "${1:-}" = "--browser" ]; then
  chromium="${WHEELSIM_CHROMIUM:-/usr/bin/chromium}"
  if [ ! -x "$chromium" ]; then
    if [ -n "${WHEELSIM_CHROMIUM:-}" ]; then
      echo "setup: WHEELSIM_CHROMIUM=$chromium is not an executable: point it at Chromium or unset it" >&2
      exit 1
    fi
    if [ "$(id -u)" -ne 0 ]; then
      echo "setup: the browser tests need Debian's Chromium at $chromium: sudo apt-get install chromium (or set WHEELSIM_CHROMIUM)" >&2
      exit 1
    fi
    apt_install chromium fonts-liberation
    if [ ! -x "$chromium" ]; then
      echo "setup: apt-get installed chromium, but $chromium is still missing" >&2
      exit 1
    fi
  fi
fi
