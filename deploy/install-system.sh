#!/usr/bin/env bash
# Install the Debian packages ltlfbt needs, now and later:
#   graphviz  - `dot`, for rendering behavior trees and automata
#   mona      - the back end of the ltlf2dfa benchmark peer
#   git
#   python3-venv - only when the python3 in use cannot create a venv
#   mesa-vulkan-drivers >= 24.3, libvulkan1, vulkan-tools
#             - Mesa's lavapipe, for SAPIEN's CPU camera rendering. Debian 12's
#               own Mesa (22.3) is too old; its backports suite has 25.x. Debian
#               13 ships a new enough Mesa.
#
# Idempotent: every package is checked with dpkg-query first, and apt is not
# touched at all when nothing is missing. `apt-get update` runs only when
# something must be installed. The backports source (when needed) is derived
# from the Debian mirror already configured for the main suite; no host name
# is written here.
#
# Usage: deploy/install-system.sh [--check]
#   --check   only report what is missing; exit 1 if anything is.
set -euo pipefail

export DEBIAN_FRONTEND=noninteractive

MESA_MIN=24.3
APT_ETC=${APT_ETC:-/etc/apt}   # overridable only to test the source parsing
PYTHON=${PYTHON:-python3}
CHECK_ONLY=0
[[ "${1:-}" == "--check" ]] && CHECK_ONLY=1

log()  { printf '    %s\n' "$*"; }
warn() { printf 'install-system: warning: %s\n' "$*" >&2; }
die()  { printf 'install-system: error: %s\n' "$*" >&2; exit 1; }

# ---- what is installed ------------------------------------------------------

installed_version() {  # prints the installed version of $1, or nothing
    local out
    out=$(dpkg-query -W -f='${Status}\t${Version}\n' "$1" 2>/dev/null) || return 0
    case "$out" in
        "install ok installed"$'\t'*) printf '%s\n' "${out#*$'\t'}" ;;
    esac
}

is_installed() { [[ -n "$(installed_version "$1")" ]]; }

python_can_venv() {
    # `-m venv --help` proves the module is there; ensurepip is what Debian's
    # split python leaves out (and what venv creation needs).
    "$PYTHON" -m venv --help >/dev/null 2>&1 &&
        "$PYTHON" -c 'import ensurepip' >/dev/null 2>&1
}

mesa_ok() {
    local v
    v=$(installed_version mesa-vulkan-drivers)
    [[ -n "$v" ]] && dpkg --compare-versions "$v" ge "$MESA_MIN"
}

missing_plain=()
for pkg in graphviz mona git; do
    is_installed "$pkg" || missing_plain+=("$pkg")
done
if ! python_can_venv; then
    is_installed python3-venv && warn "python3-venv is installed but '$PYTHON' still cannot create a venv"
    is_installed python3-venv || missing_plain+=(python3-venv)
fi

missing_mesa=()
mesa_ok || missing_mesa+=("mesa-vulkan-drivers>=$MESA_MIN")
for pkg in libvulkan1 vulkan-tools; do
    is_installed "$pkg" || missing_mesa+=("$pkg")
done

if (( ${#missing_plain[@]} == 0 && ${#missing_mesa[@]} == 0 )); then
    log "system packages present (graphviz, mona, git, venv, mesa $(installed_version mesa-vulkan-drivers))"
    exit 0
fi

log "missing: ${missing_plain[*]} ${missing_mesa[*]}"
if (( CHECK_ONLY )); then
    exit 1
fi
if [[ $(id -u) -ne 0 ]]; then
    warn "not root: skipping apt; install these by hand: ${missing_plain[*]} ${missing_mesa[*]}"
    exit 0
fi
command -v apt-get >/dev/null || die "apt-get not found; install by hand: ${missing_plain[*]} ${missing_mesa[*]}"

# ---- apt helpers ------------------------------------------------------------

APT_OPTS=(-y -q -o Dpkg::Options::=--force-confdef -o Dpkg::Options::=--force-confold)

apt_update() {
    log "apt-get update"
    apt-get -q update </dev/null >/tmp/ltlfbt-apt-update.log 2>&1 ||
        { cat /tmp/ltlfbt-apt-update.log >&2; die "apt-get update failed"; }
}

apt_install() {  # apt_install [-t SUITE] PKG...
    log "apt-get install $*"
    apt-get install "${APT_OPTS[@]}" --no-install-recommends "$@" </dev/null
}

candidate_version() {  # candidate of $1 under the default policy
    apt-cache policy "$1" 2>/dev/null | awk '/Candidate:/ {print $2; exit}'
}

# shellcheck source=/dev/null
. /etc/os-release
DISTRO_ID=${ID:-}
CODENAME=${VERSION_CODENAME:-}
if [[ -z "$CODENAME" ]] && command -v lsb_release >/dev/null; then
    CODENAME=$(lsb_release -sc 2>/dev/null || true)
fi

# Prints "URI<TAB>SIGNED_BY" for every enabled `deb` source of suite $1 found in
# /etc/apt/sources.list, sources.list.d/*.list (one-line format) and
# sources.list.d/*.sources (deb822). SIGNED_BY may be empty.
find_suite_sources() {
    local suite=$1 f
    local -a files=()
    [[ -f "$APT_ETC/sources.list" ]] && files+=("$APT_ETC/sources.list")
    for f in "$APT_ETC"/sources.list.d/*.list; do [[ -f "$f" ]] && files+=("$f"); done
    ((${#files[@]})) && awk -v suite="$suite" '
        { sub(/#.*/, "") }
        $1 == "deb" {
            opts = ""; i = 2
            if ($2 ~ /^\[/) {           # [ options ] may span several fields
                while (i <= NF) { opts = opts " " $i; if ($i ~ /\]$/) { i++; break } ; i++ }
            }
            uri = $i; s = $(i + 1)
            if (s != suite) next
            sb = ""
            if (match(opts, /signed-by=[^] ]+/)) sb = substr(opts, RSTART + 10, RLENGTH - 10)
            print uri "\t" sb
        }' "${files[@]}"
    for f in "$APT_ETC"/sources.list.d/*.sources; do
        [[ -f "$f" ]] || continue
        awk -v suite="$suite" '
            function flush(   n, i, t, s, u, hasdeb, hassuite) {
                if (enabled != "no") {
                    n = split(types, t, /[ \t]+/); hasdeb = 0
                    for (i = 1; i <= n; i++) if (t[i] == "deb") hasdeb = 1
                    n = split(suites, s, /[ \t]+/); hassuite = 0
                    for (i = 1; i <= n; i++) if (s[i] == suite) hassuite = 1
                    if (hasdeb && hassuite) {
                        n = split(uris, u, /[ \t]+/)
                        for (i = 1; i <= n; i++) if (u[i] != "") print u[i] "\t" signedby
                    }
                }
                types = suites = uris = signedby = enabled = ""; last = ""
            }
            /^[ \t]*#/ { next }
            /^[ \t]*$/ { flush(); next }
            /^[ \t]/ { # continuation line
                v = $0; sub(/^[ \t]+/, "", v)
                if (last == "uris") uris = uris " " v
                else if (last == "suites") suites = suites " " v
                else if (last == "types") types = types " " v
                next
            }
            {
                key = tolower($0); sub(/:.*/, "", key)
                v = $0; sub(/^[^:]*:[ \t]*/, "", v); sub(/[ \t]+$/, "", v)
                last = key
                if (key == "types") types = v
                else if (key == "suites") suites = v
                else if (key == "uris") uris = v
                else if (key == "signed-by") signedby = v
                else if (key == "enabled") enabled = tolower(v)
            }
            END { flush() }' "$f"
    done
}

ensure_backports_source() {  # returns 0 if a new source was written
    local bp="$CODENAME-backports" line uri sb dest
    if [[ -n "$(find_suite_sources "$bp")" ]]; then
        log "$bp already configured"
        return 1
    fi
    line=$(find_suite_sources "$CODENAME" | grep -v -- '-security' | head -n1 || true)
    [[ -n "$line" ]] || die "no apt source for suite '$CODENAME' found to derive $bp from"
    uri=${line%%$'\t'*}
    sb=${line#*$'\t'}
    dest=$APT_ETC/sources.list.d/ltlfbt-$bp.sources
    log "adding $bp from the configured mirror ($uri) -> $dest"
    {
        echo "# Written by ltlfbt deploy/install-system.sh (derived from the main suite's source)"
        echo "Types: deb"
        echo "URIs: $uri"
        echo "Suites: $bp"
        echo "Components: main"
        [[ -n "$sb" ]] && echo "Signed-By: $sb"
    } >"$dest"
    return 0
}

# ---- install ----------------------------------------------------------------

echo "==> installing missing system packages"
apt_update

if ((${#missing_plain[@]})); then
    apt_install "${missing_plain[@]}"
fi

if ((${#missing_mesa[@]})); then
    mesa_pkgs=(mesa-vulkan-drivers libvulkan1 vulkan-tools)
    cand=$(candidate_version mesa-vulkan-drivers)
    if [[ -n "$cand" && "$cand" != "(none)" ]] && dpkg --compare-versions "$cand" ge "$MESA_MIN"; then
        apt_install "${mesa_pkgs[@]}"
    elif [[ "$DISTRO_ID" == debian && -n "$CODENAME" ]]; then
        log "stock mesa-vulkan-drivers is ${cand:-absent} (< $MESA_MIN): using $CODENAME-backports"
        if ensure_backports_source; then apt_update; fi
        apt_install -t "$CODENAME-backports" "${mesa_pkgs[@]}"
    else
        warn "mesa-vulkan-drivers candidate is ${cand:-absent} (< $MESA_MIN) and this is not Debian; installing it anyway"
        apt_install "${mesa_pkgs[@]}"
    fi
    if ! mesa_ok; then
        warn "mesa-vulkan-drivers is $(installed_version mesa-vulkan-drivers) (< $MESA_MIN): SAPIEN CPU rendering will not work"
    fi
fi

python_can_venv || die "'$PYTHON' still cannot create a virtual environment"
log "done: graphviz $(installed_version graphviz), mona $(installed_version mona), mesa-vulkan-drivers $(installed_version mesa-vulkan-drivers)"
