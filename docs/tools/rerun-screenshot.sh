#!/usr/bin/env bash
# rerun-screenshot.sh - save a PNG of a Rerun recording (.rrd) as the native
# Rerun viewer draws it, on a headless machine (no GPU, no display).
#
# Usage:
#   docs/tools/rerun-screenshot.sh RECORDING.rrd OUT.png [WIDTHxHEIGHT]
#
#   WIDTHxHEIGHT is the viewer window size in logical points (default 1600x1000).
#
# How it works (default mode, "xvfb"):
#   The native viewer runs under a virtual X server (xvfb-run) and draws with
#   Mesa's software Vulkan driver (lavapipe/llvmpipe). It is started with
#   `rerun --screenshot-to`, which takes the screenshot 10 frames after the
#   viewer starts. That setting can't be changed and there is no delay flag,
#   so a big recording may not be fully loaded by then.
#   The viewer renders the screenshot at 2x scale, so the PNG is
#   (2*WIDTH)x(2*HEIGHT) pixels. After saving, rerun 0.36.3 panics when it quits
#   (exit code 102, "Failed to take store hub from the Viewer"). That is
#   harmless, so success is judged by whether the PNG was written.
#
# Delayed mode (for big recordings): set RERUN_SCREENSHOT_DELAY=SECONDS.
#   The viewer runs with `rerun --headless` (no X server needed). After waiting
#   that many seconds, the script asks it for a screenshot over gRPC, using the
#   rerun SDK's rerun.experimental.ViewerClient.save_screenshot. The PNG is
#   WIDTHxHEIGHT at 1x, and the top bar shows the "Software rasterizer" /
#   "Docker" warning chips.
#
# Environment:
#   RERUN                   viewer executable (default: <repo>/.venv/bin/rerun,
#                           otherwise `rerun` on PATH)
#   RERUN_PYTHON            Python that has the rerun SDK, used only in delayed
#                           mode (default: the python next to $RERUN, else python3)
#   RERUN_SCREENSHOT_DELAY  seconds; if set and > 0, use delayed mode
#   RERUN_SCREENSHOT_TIMEOUT  seconds before giving up (default 300)
#
# Needs (this script installs nothing itself):
#   Debian packages (xvfb mode):
#     xvfb xauth mesa-vulkan-drivers libvulkan1 libegl1 libx11-xcb1
#     libxcursor1 libxi6 libxkbcommon-x11-0
#   Debian packages (delayed mode): mesa-vulkan-drivers libvulkan1
#   Python: rerun-sdk (same version as the viewer), already in the repo's .venv
#   npm packages: none
#   Install with:
#     apt-get install -y xvfb xauth mesa-vulkan-drivers libvulkan1 libegl1 \
#       libx11-xcb1 libxcursor1 libxi6 libxkbcommon-x11-0
#
# Notes:
#   * Always starts a new viewer (`--port auto`). Without that, rerun streams
#     the file to any viewer already listening on port 9876 and writes no PNG.
#   * WGPU_BACKEND is forced to vulkan. The GL backend (llvmpipe) is rejected
#     by the viewer ("Adapter does not support drawing to texture format R32Float").
#   * Only the viewer's own processes are stopped: the process group it was
#     started in (delayed mode), or via timeout(1).

set -euo pipefail

prog=$(basename "$0")
die() { echo "$prog: $*" >&2; exit 1; }

usage() {
    sed -n '2,/^$/p' "$0" | sed -n 's/^# \{0,1\}//p' | sed -n '1,8p' >&2
    exit 2
}

[[ $# -ge 2 && $# -le 3 ]] || usage
rec=$1
out=$2
size=${3:-1600x1000}

[[ -f "$rec" ]] || die "recording not found: $rec"
[[ "$size" =~ ^([0-9]+)x([0-9]+)$ ]] || die "size must be WIDTHxHEIGHT, got: $size"
width=${BASH_REMATCH[1]}
height=${BASH_REMATCH[2]}
[[ "$out" == *.png || "$out" == *.PNG ]] || die "output must end in .png: $out"

delay=${RERUN_SCREENSHOT_DELAY:-0}
timeout_s=${RERUN_SCREENSHOT_TIMEOUT:-300}
[[ "$delay" =~ ^[0-9]+$ ]] || die "RERUN_SCREENSHOT_DELAY must be whole seconds"
[[ "$timeout_s" =~ ^[0-9]+$ ]] || die "RERUN_SCREENSHOT_TIMEOUT must be whole seconds"

# --- locate tools -----------------------------------------------------------
script_dir=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo_root=$(cd "$script_dir/../.." && pwd)
if [[ -z "${RERUN:-}" ]]; then
    if [[ -x "$repo_root/.venv/bin/rerun" ]]; then
        RERUN="$repo_root/.venv/bin/rerun"
    else
        RERUN=$(command -v rerun || true)
    fi
fi
[[ -n "$RERUN" && -x "$RERUN" ]] ||
    die "rerun viewer not found (set RERUN=..., or install rerun-sdk into $repo_root/.venv)"

missing_pkgs=()
need_cmd() { command -v "$1" >/dev/null 2>&1 || missing_pkgs+=("$2"); }
ld_cache=$(ldconfig -p 2>/dev/null || /sbin/ldconfig -p 2>/dev/null || true)
need_lib() { grep -q "^[[:space:]]*$1 " <<<"$ld_cache" || missing_pkgs+=("$2"); }

need_cmd timeout coreutils
need_lib libvulkan.so.1 libvulkan1
compgen -G '/usr/share/vulkan/icd.d/lvp_icd*.json' >/dev/null || missing_pkgs+=(mesa-vulkan-drivers)
if (( delay == 0 )); then
    need_cmd xvfb-run xvfb
    need_cmd Xvfb xvfb
    need_cmd xauth xauth
    need_lib libEGL.so.1 libegl1
    need_lib libX11-xcb.so.1 libx11-xcb1
    need_lib libXcursor.so.1 libxcursor1
    need_lib libXi.so.6 libxi6
    need_lib libxkbcommon-x11.so.0 libxkbcommon-x11-0
fi
if (( ${#missing_pkgs[@]} )); then
    mapfile -t missing_pkgs < <(printf '%s\n' "${missing_pkgs[@]}" | sort -u)
    die "missing Debian packages; install with:
    apt-get install -y ${missing_pkgs[*]}"
fi

if (( delay > 0 )); then
    if [[ -z "${RERUN_PYTHON:-}" ]]; then
        if [[ -x "$(dirname "$RERUN")/python" ]]; then
            RERUN_PYTHON="$(dirname "$RERUN")/python"
        else
            RERUN_PYTHON=$(command -v python3 || true)
        fi
    fi
    [[ -n "$RERUN_PYTHON" ]] && "$RERUN_PYTHON" -c 'import rerun.experimental' 2>/dev/null ||
        die "delayed mode needs a Python with rerun-sdk (pip install rerun-sdk==<viewer version>); set RERUN_PYTHON"
fi

# --- run --------------------------------------------------------------------
work=$(mktemp -d "${TMPDIR:-/tmp}/rerun-screenshot.XXXXXX")
viewer_pgid=""
cleanup() {
    if [[ -n "$viewer_pgid" ]]; then
        kill -TERM -- "-$viewer_pgid" 2>/dev/null || true
        for _ in 1 2 3 4 5 6 7 8 9 10; do
            kill -0 -- "-$viewer_pgid" 2>/dev/null || break
            sleep 0.5
        done
        kill -KILL -- "-$viewer_pgid" 2>/dev/null || true
    fi
    rm -rf "$work"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

mkdir -m 700 "$work/xdg"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$work/xdg}"
export WGPU_BACKEND=vulkan
export RUST_LOG="${RUST_LOG:-info}"

rec_abs=$(cd "$(dirname "$rec")" && pwd)/$(basename "$rec")
tmp_png="$work/shot.png"
log="$work/viewer.log"
start=$(date +%s)

show_log() { echo "---- viewer log (last 40 lines) ----" >&2; grep -v '^ *[0-9]*: ' "$log" | tail -n 40 >&2 || true; }

if (( delay == 0 )); then
    # The screenshotter resizes the window (placed at 0,0) to 2x. Xvfb's mouse
    # pointer sits at the screen centre; make the screen more than twice as wide
    # as that window so the pointer is outside it (otherwise a hover tooltip /
    # highlight can end up in the picture).
    rc=0
    timeout --kill-after=15 "$timeout_s" \
        xvfb-run -a -s "-screen 0 $((4 * width + 16))x$((2 * height))x24" \
        "$RERUN" --port auto "$rec_abs" \
        --window-size "${width}x${height}" --screenshot-to "$tmp_png" \
        >"$log" 2>&1 || rc=$?
    if [[ ! -s "$tmp_png" ]]; then
        show_log
        (( rc == 124 || rc == 137 )) && die "timed out after ${timeout_s}s (RERUN_SCREENSHOT_TIMEOUT)"
        die "viewer exited with code $rc and wrote no screenshot"
    fi
else
    # Own session/process group, so cleanup can stop exactly the viewer's processes.
    setsid "$RERUN" --headless --port auto --window-size "${width}x${height}" "$rec_abs" \
        >"$log" 2>&1 &
    viewer_pid=$!
    viewer_pgid=$(ps -o pgid= -p "$viewer_pid" | tr -d ' ' || true)
    [[ -n "$viewer_pgid" ]] || viewer_pgid=$viewer_pid
    port=""
    while [[ -z "$port" ]]; do
        port=$(sed -n 's/.*Listening for gRPC connections on [^ ]*:\([0-9][0-9]*\)\..*/\1/p' "$log" | head -n 1)
        [[ -n "$port" ]] && break
        kill -0 "$viewer_pid" 2>/dev/null || { show_log; die "viewer exited before it started listening"; }
        (( $(date +%s) - start < timeout_s )) || { show_log; die "timed out waiting for the viewer to start"; }
        sleep 0.5
    done
    sleep "$delay"
    kill -0 "$viewer_pid" 2>/dev/null || { show_log; die "viewer died while loading"; }
    RUST_LOG=warn timeout "$timeout_s" "$RERUN_PYTHON" - "rerun+http://127.0.0.1:$port/proxy" "$tmp_png" <<'PY' ||
import sys
from rerun.experimental import ViewerClient
ViewerClient.connect(sys.argv[1]).save_screenshot(sys.argv[2])
PY
        { show_log; die "screenshot request over gRPC failed"; }
    [[ -s "$tmp_png" ]] || { show_log; die "viewer wrote no screenshot"; }
fi

# Check it is a PNG and read its size from the IHDR chunk.
magic=$(od -An -tx1 -N8 "$tmp_png" | tr -d ' \n')
[[ "$magic" == 89504e470d0a1a0a ]] || die "viewer output is not a PNG"
read -r pw ph < <(od -An -tu1 -j16 -N8 "$tmp_png" |
    awk '{print ($1*16777216+$2*65536+$3*256+$4), ($5*16777216+$6*65536+$7*256+$8)}')

mkdir -p "$(dirname "$out")"
mv -f "$tmp_png" "$out"
echo "$prog: wrote $out (${pw}x${ph} px) in $(( $(date +%s) - start ))s (viewer shutdown not counted)"
