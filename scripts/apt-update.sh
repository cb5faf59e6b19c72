#!/usr/bin/env bash
# `apt-get update`, waiting while another apt process holds the package lists' lock (up to 10
# minutes). DPkg::Lock::Timeout waits for dpkg's lock only: on a fresh machine .ci/run's
# browser install and the local Slurm's install both update the lists at once, and the second
# failed at once on /var/lib/apt/lists/lock, then installed from lists that were not there.
# Usage: scripts/apt-update.sh LOGFILE
set -uo pipefail
log=${1:?usage: apt-update.sh LOGFILE}
for _ in $(seq 1 120); do
  if apt-get -o DPkg::Lock::Timeout=600 update -qq >"$log" 2>&1; then
    exit 0
  fi
  grep -q "Could not get lock" "$log" || exit 1
  sleep 5
done
exit 1
