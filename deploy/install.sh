#!/usr/bin/env bash
# Installs tetra-teleop on a robot PC (edge service) or a router host.
#
#   sudo deploy/install.sh [--prefix DIR] [--confdir DIR] [--user NAME] [--robot-id ID] [--router]
#                          [--destdir DIR] [--no-venv]
#
# Creates the service user, a virtual environment with the package in PREFIX/venv, the configuration
# directory (robot.toml from deploy/robot.example.toml unless one exists), the systemd units and the udev
# rules. --destdir stages everything under DIR without touching the running system (no user, no
# systemctl, no udevadm): that is how the test suite checks this script.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/.." && pwd)
prefix=/opt/tetra-teleop
confdir=/etc/tetra-teleop
statedir=/var/lib/tetra-teleop
user=tetra
robot_id=tetra1
destdir=""
venv=1
router=0
while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) prefix=$2; shift 2 ;;
    --confdir) confdir=$2; shift 2 ;;
    --user) user=$2; shift 2 ;;
    --robot-id) robot_id=$2; shift 2 ;;
    --destdir) destdir=$2; shift 2 ;;
    --no-venv) venv=0; shift ;;
    --router) router=1; shift ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    *) echo "install.sh: unknown option $1" >&2; exit 2 ;;
  esac
done

render() {  # render TEMPLATE OUTPUT
  sed -e "s|@PREFIX@|$prefix|g" -e "s|@CONFDIR@|$confdir|g" -e "s|@STATEDIR@|$statedir|g" \
      -e "s|@USER@|$user|g" -e "s|@ROBOT_ID@|$robot_id|g" "$1" > "$2"
  if grep -q '@[A-Z_]*@' "$2"; then echo "install.sh: unfilled placeholder in $2" >&2; exit 1; fi
}

units="$destdir/etc/systemd/system"
rules="$destdir/etc/udev/rules.d"
mkdir -p "$units" "$rules" "$destdir$confdir" "$destdir$prefix/share/doc/tetra-teleop" "$destdir$statedir"

if [ -z "$destdir" ] && ! id "$user" >/dev/null 2>&1; then
  useradd --system --home-dir "$statedir" --shell /usr/sbin/nologin "$user"
fi
if [ "$venv" = 1 ]; then
  python3 -m venv "$destdir$prefix/venv"
  "$destdir$prefix/venv/bin/pip" install --quiet "$repo[hw,record]" || "$destdir$prefix/venv/bin/pip" install --quiet "$repo[record]"
fi

cp "$repo/README.md" "$destdir$prefix/share/doc/tetra-teleop/"
render "$here/systemd/tetra-edge.service.in" "$units/tetra-edge.service"
render "$here/systemd/tetra-router.service.in" "$units/tetra-router.service"
cp "$here"/udev/*.rules "$rules/"
[ -f "$destdir$confdir/robot.toml" ] || cp "$here/robot.example.toml" "$destdir$confdir/robot.toml"
[ -f "$destdir$confdir/router.json5" ] || cp "$here/zenoh/router.json5" "$destdir$confdir/router.json5"

if [ -z "$destdir" ]; then
  chown -R "$user:$user" "$statedir"
  udevadm control --reload-rules && udevadm trigger || true
  systemctl daemon-reload
  if [ "$router" = 1 ]; then systemctl enable --now tetra-router.service; fi
  echo "edit $confdir/robot.toml, then: systemctl enable --now tetra-edge.service"
else
  echo "staged under $destdir"
fi
