#!/usr/bin/env bash
# Gives SAPIEN a Vulkan device on a machine without a GPU: Mesa's lavapipe from
# bookworm-backports (bookworm's own mesa 22.3 lacks descriptorBindingPartiallyBound,
# which SAPIEN requires). Does nothing where SAPIEN already finds a render device.
# Also a C compiler where there is none: the fused CPU kernel (agents/common/fused.py) and
# torch.compile build with it.
# Usage: setup_system.sh PYTHON   (the venv's python, with sapien installed)
set -euo pipefail
python=${1:?usage: setup_system.sh PYTHON}

if ! command -v "${CC:-cc}" >/dev/null; then
  if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gcc libc6-dev >/dev/null
    echo "setup_system: installed gcc"
  else
    echo "setup_system: no C compiler: planning and updates run on torch ops, slower; install gcc" >&2
  fi
fi

sapien_has_device() {
  # A broken driver can crash the process, so probe in a child.
  "$python" -c "import sapien; sapien.render.RenderSystem()" >/dev/null 2>&1
}

if sapien_has_device; then
  echo "setup_system: SAPIEN finds a render device; no Debian packages needed"
  exit 0
fi
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
  echo "setup_system: SAPIEN finds no Vulkan device, and installing Mesa's lavapipe needs root and" \
       "apt-get; see 'Without root' in docs/install.md" >&2
  exit 1
fi

export DEBIAN_FRONTEND=noninteractive
codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-}")
if [ "$codename" = bookworm ]; then
  backports=/etc/apt/sources.list.d/bookworm-backports.sources
  if [ ! -f "$backports" ]; then
    # Same mirror and key as the machine's own bookworm entry.
    mirror=$(awk '/^URIs:/{u=$2} /^Suites:.*bookworm( |$)/{print u; exit}' /etc/apt/sources.list.d/*.sources 2>/dev/null || true)
    [ -n "$mirror" ] || mirror=$(awk '$1=="deb" && $3=="bookworm"{print $2; exit}' /etc/apt/sources.list 2>/dev/null || true)
    [ -n "$mirror" ] || { echo "setup_system: no bookworm apt source found to derive backports from" >&2; exit 1; }
    printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
      "$mirror" > "$backports"
  fi
  apt-get update -qq
  apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
else  # newer Debian/Ubuntu releases ship a recent enough Mesa
  apt-get update -qq
  apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
fi
if ! sapien_has_device; then
  echo "setup_system: installed mesa-vulkan-drivers, but SAPIEN still finds no Vulkan device" >&2
  exit 1
fi
echo "setup_system: mesa-vulkan-drivers $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers) gives SAPIEN a CPU Vulkan device"
