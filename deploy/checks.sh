# The checks deploy/build.sh makes before it builds and before it packs a binary, as functions a
# test can call many times (tests/integration/deploy_checks.rs). Source it; it sets no options.
#
# No pipeline here feeds a reader that may stop early (`head -n1`, `grep -q`): under pipefail the
# writer would die of SIGPIPE at random and turn a pass into a failure, or a refusal into a pass.
# Each command's whole output is captured first and parsed in the shell.

# The C library's version, e.g. "2.36", on stdout.
glibc_version() {
    local out
    out=$(getconf GNU_LIBC_VERSION) || return 1
    # "glibc 2.36"
    if [[ $out =~ ([0-9]+)\.([0-9]+)$ ]]; then
        printf '%s.%s\n' "${BASH_REMATCH[1]}" "${BASH_REMATCH[2]}"
    else
        echo "cannot read a glibc version from getconf: '$out'" >&2
        return 1
    fi
}

# Succeeds when glibc is at least 2.34: a static glibc resolves host names (actors find
# `learner`) without NSS modules only from 2.34 on; older ones would need libnss_dns.so at run
# time, which a scratch image does not have.
require_glibc_234() {
    local v major minor
    v=$(glibc_version) || return 1
    major=${v%%.*}
    minor=${v#*.}
    if ((major < 2 || (major == 2 && minor < 34))); then
        echo "glibc $v is older than 2.34; a static build could not resolve host names" >&2
        return 1
    fi
}

# Succeeds when the ELF file $1 has no NEEDED entry, i.e. it can run FROM scratch.
require_static() {
    local bin=$1 dynamic
    dynamic=$(readelf -d "$bin") || { echo "readelf cannot read $bin" >&2; return 1; }
    if [[ $dynamic == *"(NEEDED)"* ]]; then
        echo "$bin needs shared libraries; it cannot run FROM scratch" >&2
        return 1
    fi
}
