#!/usr/bin/env bash
# Install YARP's Python bindings (yarp-middleware 3.5.0) into a virtual environment.
#
# PyPI has no YARP wheel for this platform: the sdist builds YARP itself (9-11 minutes on 2 cores). The
# built wheel is cached under ${XDG_CACHE_HOME:-~/.cache}/tactile-mw/wheels/, so a second install takes
# seconds. Usage: scripts/install-yarp.sh VENV_PYTHON
set -euo pipefail

PY=${1:?usage: install-yarp.sh VENV_PYTHON}
[ -x "$PY" ] || { echo "install-yarp: error: $PY is not a Python executable; run make install first" >&2; exit 1; }
PY=$(cd "$(dirname "$PY")" && pwd)/$(basename "$PY")
VERSION=3.5.0
CACHE=${XDG_CACHE_HOME:-$HOME/.cache}/tactile-mw/wheels
# The build is CPU-heavy; on a shared machine it yields to interactive work.
NICE=${YARP_BUILD_NICE:-nice -n 10}

say() { echo "install-yarp: $*"; }
fail() { echo "install-yarp: error: $*" >&2; exit 1; }

installed() {
    "$PY" - "$VERSION" <<'PYEOF' 2>/dev/null
import sys
from importlib.metadata import version
import yarp  # noqa: F401
sys.exit(0 if version("yarp-middleware") == sys.argv[1] else 1)
PYEOF
}

if installed; then
    say "yarp-middleware $VERSION already installed"
    exit 0
fi

PYTAG=$("$PY" -c 'import sys; print(f"cp{sys.version_info[0]}{sys.version_info[1]}")')
mkdir -p "$CACHE"
shopt -s nullglob
cached=("$CACHE"/yarp_middleware-"$VERSION"-"$PYTAG"-*.whl)
shopt -u nullglob
if [ ${#cached[@]} -gt 0 ]; then
    say "installing the cached wheel ${cached[0]}"
    "$PY" -m pip install --quiet --no-deps "${cached[0]}"
    installed || fail "the cached wheel ${cached[0]} installed but 'import yarp' fails; delete it and run again"
    exit 0
fi

# System packages: the compiler, SWIG (generates the bindings), ACE and Eigen (YARP's dependencies).
missing=()
command -v g++ >/dev/null 2>&1 || missing+=(g++)
command -v swig >/dev/null 2>&1 || missing+=(swig)
[ -f /usr/include/ace/ACE.h ] || missing+=(libace-dev)
[ -d /usr/include/eigen3 ] || missing+=(libeigen3-dev)
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        say "installing system packages: ${missing[*]}"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
    else
        fail "building YARP needs ${missing[*]}, which are missing; install them (Debian/Ubuntu: sudo apt-get install ${missing[*]}) and run 'make install-yarp' again"
    fi
fi

say "building yarp-middleware $VERSION from source (about 10 minutes on 2 cores)"
"$PY" -m pip install --quiet wheel "setuptools>=45" "setuptools_scm[toml]>=6.0" \
    "cmake-build-extension>=0.3.2" "cmake>=3.18.2" ninja ycm_cmake_modules

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# No wheel exists for this platform, so this fetches the sdist; without isolation its metadata step uses
# the build tools just installed instead of building them again from source.
"$PY" -m pip download --quiet --no-deps --no-build-isolation -d "$work" "yarp-middleware==$VERSION"
sdist=$(find "$work" -maxdepth 1 -name 'yarp?middleware-*.tar.gz' | head -n 1)
[ -n "$sdist" ] || fail "pip download found no yarp-middleware $VERSION sdist"
tar -xzf "$sdist" -C "$work"
src=$(find "$work" -maxdepth 1 -type d -name 'yarp*middleware-*' | head -n 1)
[ -n "$src" ] || fail "the yarp-middleware sdist did not unpack as expected (in $work)"

# YARP 3.5.0 predates GCC 12's leaner headers (std::exchange, std::ostream_iterator, ... are no longer
# pulled in transitively); CMake 4 refuses the bundled thrift/dirent CMakeLists without the policy minimum.
includes=""
for header in utility limits cstdint iterator algorithm functional memory cstring string sstream array \
    stdexcept cmath mutex thread; do
    includes="$includes -include $header"
done
# tactile-mw uses none of YARP's device and carrier plugins (its ports use the tcp carrier, built into
# libYARP_os): leaving them out saves a third of the build.
sed -i 's|"-DYARP_COMPILE_UNMAINTAINED:BOOL=OFF",|&\n                "-DYARP_COMPILE_DEVICE_PLUGINS:BOOL=OFF",\n                "-DYARP_COMPILE_CARRIER_PLUGINS:BOOL=OFF",|' \
    "$src/setup.py"
grep -q YARP_COMPILE_DEVICE_PLUGINS "$src/setup.py" || fail "could not set the build options in $src/setup.py"
(
    cd "$src"
    CXXFLAGS="${CXXFLAGS:-}$includes" CMAKE_POLICY_VERSION_MINIMUM=3.5 \
        $NICE "$PY" -m pip wheel --no-build-isolation --no-deps -w "$work/dist" . > "$work/build.log" 2>&1
) || { tail -n 40 "$work/build.log" >&2; fail "building yarp-middleware failed (last lines above)"; }

wheel=$(find "$work/dist" -name 'yarp_middleware-*.whl' | head -n 1)
[ -n "$wheel" ] || fail "the build made no wheel (see $work/build.log)"
cp "$wheel" "$CACHE/"
say "cached $(basename "$wheel") in $CACHE"
"$PY" -m pip install --quiet --no-deps "$CACHE/$(basename "$wheel")"
installed || fail "yarp-middleware installed but 'import yarp' fails"
say "yarp-middleware $VERSION installed"
