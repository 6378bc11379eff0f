#!/usr/bin/env bash
# RUSTC_WRAPPER for a stable-toolchain libFuzzer build without cargo-fuzz (what `.ci/run` does):
# adds the sanitizer-coverage flags that `cargo fuzz build --sanitizer none` adds, but only to the
# crates whose code the readers run (the core, the glTF and JSON parsers, the fuzz targets; not
# proc-macros, which load into rustc without the coverage runtime), so
# that the rest (serde, glam, ...) builds without the instrumentation, faster.
rustc=$1
shift
crate=
prev=
for a in "$@"; do
  [ "$prev" = "--crate-name" ] && crate=$a
  prev=$a
done
case "$crate" in
  cvp_core | cvp_fuzz | gltf | text_mesh | gltf_json | serde_json | base64)
    exec "$rustc" "$@" -Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
      -Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
      -Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing -Cdebug-assertions -Coverflow-checks
    ;;
  *) exec "$rustc" "$@" ;;
esac
