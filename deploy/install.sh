#!/usr/bin/env bash
# Install swarmd on a robot (or into a staging tree with --prefix). Safe to run again: it
# upgrades the venv and the unit in place and never overwrites a config or a key.
#
#   sudo deploy/install.sh [options] [NAME...]
#
# NAME is a robot's agent id; each gets swarmd@NAME enabled (and /etc/swarmd/NAME.toml from
# --config, and its certificate from --keys, when given and not already there).
#
# Options:
#   --source DIR           checkout to install (default: the one holding this script)
#   --prefix DIR           install under DIR instead of /; no user is created, nothing is
#                          chowned and systemctl only links units (systemctl --root=DIR)
#   --no-systemctl         do not call systemctl at all
#   --python PY            interpreter for the venv (default: python3.11, else python3; >= 3.11)
#   --system-site-packages let the venv see the system's packages (JetPack's, for instance)
#   --pip-args "ARGS"      extra arguments for pip install, e.g. "--no-index --find-links W"
#                          to install offline from wheels built elsewhere
#   --config FILE          config to copy to /etc/swarmd/NAME.toml when that file is absent
#   --keys DIR             a `swarmctl keys` directory: copies ca.crt and robots/NAME.{crt,key}
#                          to /etc/swarmd/keys/ when absent (never ca.key), and
#                          robots/NAME.sign.crt/.sign.key when present
#   --now                  also start (or restart) swarmd@NAME
set -euo pipefail

usage() { sed -n '2,/^set -euo/p' "$0" | sed -e '$d' -e 's/^# \{0,1\}//'; }
die() { echo "install.sh: $*" >&2; exit 2; }
say() { echo "install.sh: $*"; }

script_dir=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
source_dir=$(cd "$script_dir/.." && pwd)
prefix=""
use_systemctl=1
python=""
system_site=0
pip_args=""
config=""
keys=""
start_now=0
names=()

while (($#)); do
    case "$1" in
        --source) source_dir=${2:?--source needs a directory}; shift 2 ;;
        --prefix) prefix=${2:?--prefix needs a directory}; shift 2 ;;
        --no-systemctl) use_systemctl=0; shift ;;
        --python) python=${2:?--python needs an interpreter}; shift 2 ;;
        --system-site-packages) system_site=1; shift ;;
        --pip-args) pip_args=${2?--pip-args needs a value}; shift 2 ;;
        --config) config=${2:?--config needs a file}; shift 2 ;;
        --keys) keys=${2:?--keys needs a directory}; shift 2 ;;
        --now) start_now=1; shift ;;
        -h | --help) usage; exit 0 ;;
        -*) die "unknown option $1 (see --help)" ;;
        *) names+=("$1"); shift ;;
    esac
done

name_re='^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$'
for n in "${names[@]}"; do
    [[ $n =~ $name_re ]] || die "bad robot name '$n' (1-64 of A-Z a-z 0-9 _ . -)"
done
[[ -f $source_dir/pyproject.toml ]] || die "$source_dir is not a swarmd checkout (no pyproject.toml)"
[[ -f $script_dir/swarmd@.service ]] || die "swarmd@.service missing next to $0"
[[ -z $config || -f $config ]] || die "config $config does not exist"
[[ -z $keys || -f $keys/ca.crt ]] || die "$keys has no ca.crt (make it with: swarmctl keys init)"
source_dir=$(cd "$source_dir" && pwd)

if [[ -n $prefix ]]; then
    mkdir -p "$prefix"
    prefix=$(cd "$prefix" && pwd)
    as_root=0
else
    [[ $(id -u) -eq 0 ]] || die "run as root (or use --prefix DIR to stage into a directory)"
    as_root=1
fi

opt=$prefix/opt/swarmd
etc=$prefix/etc/swarmd
unit_dir=$prefix/etc/systemd/system

# --- user -----------------------------------------------------------------------------
if ((as_root)); then
    if ! getent group swarmd >/dev/null; then
        groupadd --system swarmd
        say "created group swarmd"
    fi
    if ! id -u swarmd >/dev/null 2>&1; then
        # No login, no home of its own: the unit gives it $STATE_DIRECTORY as HOME.
        useradd --system --gid swarmd --groups dialout --home-dir /var/lib/swarmd \
            --no-create-home --shell /usr/sbin/nologin --comment "swarmd swarm daemon" swarmd
        say "created user swarmd"
    else
        usermod --append --groups dialout swarmd
    fi
fi

# --- venv -----------------------------------------------------------------------------
if [[ -z $python ]]; then
    if command -v python3.11 >/dev/null; then python=python3.11; else python=python3; fi
fi
command -v "$python" >/dev/null || die "no interpreter '$python' (install python3.11 and python3.11-venv)"
"$python" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
    || die "$python is $("$python" -V 2>&1); swarmd needs Python >= 3.11 (use --python)"

mkdir -p "$opt"
venv_args=()
if ((system_site)); then venv_args+=(--system-site-packages); fi
if [[ ! -x $opt/venv/bin/python ]]; then
    "$python" -m venv "${venv_args[@]}" "$opt/venv"
    say "created venv $opt/venv"
fi
# pip_args is a user-supplied word list on purpose.
# shellcheck disable=SC2086
"$opt/venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade \
    $pip_args "$source_dir"
[[ -x $opt/venv/bin/swarmd ]] || die "pip did not install $opt/venv/bin/swarmd"
say "installed swarmd from $source_dir into $opt/venv"
# The daemon runs under python -OO (swarmd.startup_env: no docstrings, 2.4 MB less RSS);
# pip compiled the modules with them. Compiled once here, the daemon does not compile its
# libraries at every start (0.4 s of CPU).
"$opt/venv/bin/python" -OO -m compileall -q "$opt/venv/lib" >/dev/null ||
    say "some modules did not compile under -OO; the daemon compiles those at start"

install -d -m 0755 "$opt/share" "$opt/share/examples"
install -m 0644 "$script_dir/README.md" "$opt/share/README.md"
install -m 0644 "$script_dir"/examples/*.toml "$opt/share/examples/"

# --- /etc -----------------------------------------------------------------------------
# Configs and keys are readable by the daemon's group only; root owns them so a
# compromised daemon cannot rewrite its own identity or policy.
install -d -m 0750 "$etc" "$etc/keys"
if ((as_root)); then chgrp swarmd "$etc" "$etc/keys"; fi

copy_new() { # src dst mode: copy unless dst exists
    if [[ -e $2 ]]; then
        say "kept existing $2"
    else
        install -m "$3" "$1" "$2"
        if ((as_root)); then chgrp swarmd "$2"; fi
        say "wrote $2"
    fi
}

for n in "${names[@]}"; do
    if [[ -n $config ]]; then copy_new "$config" "$etc/$n.toml" 0640; fi
    if [[ -n $keys ]]; then
        copy_new "$keys/ca.crt" "$etc/keys/ca.crt" 0644
        [[ -f $keys/robots/$n.crt && -f $keys/robots/$n.key ]] \
            || die "$keys has no robots/$n.crt and .key (make them with: swarmctl keys robot $n)"
        copy_new "$keys/robots/$n.crt" "$etc/keys/$n.crt" 0644
        copy_new "$keys/robots/$n.key" "$etc/keys/$n.key" 0640
        # The Ed25519 signing pair for what this robot originates (events), when made.
        if [[ -f $keys/robots/$n.sign.crt && -f $keys/robots/$n.sign.key ]]; then
            copy_new "$keys/robots/$n.sign.crt" "$etc/keys/$n.sign.crt" 0644
            copy_new "$keys/robots/$n.sign.key" "$etc/keys/$n.sign.key" 0640
        fi
    fi
    [[ -e $etc/$n.toml ]] || say "no $etc/$n.toml yet: copy one from $opt/share/examples/"
done

# --- systemd --------------------------------------------------------------------------
install -d -m 0755 "$unit_dir"
install -m 0644 "$script_dir/swarmd@.service" "$unit_dir/swarmd@.service"
say "installed $unit_dir/swarmd@.service"

if ((use_systemctl)); then
    if [[ -n $prefix ]]; then
        # Offline: only creates the [Install] symlinks inside the tree.
        for n in "${names[@]}"; do systemctl --root="$prefix" --quiet enable "swarmd@$n.service"; done
    else
        systemctl daemon-reload
        for n in "${names[@]}"; do
            systemctl --quiet enable "swarmd@$n.service"
            if ((start_now)); then
                systemctl restart "swarmd@$n.service"
                say "started swarmd@$n (journalctl -u swarmd@$n -f)"
            fi
        done
    fi
    if ((${#names[@]})); then say "enabled: ${names[*]/#/swarmd@}"; fi
fi
say "done"
