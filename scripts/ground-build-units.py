#!/usr/bin/env python3
"""Which units the ground build compiles that the workspace's build has not compiled already.

scripts/test.sh builds the workspace, then the CLI with the ground feature only, in the same
target folder; shared/workspace-hack keeps the two builds' third-party features the same, so
the second build compiles only the trackdrop crates whose own features differ. After a change of
dependencies, run this: a third-party crate in its list is one to add to the hack crate with the
features printed beside it (host-side units, those of build scripts and proc-macros, go under
its build-dependencies). It reads cargo's unit graph, an unstable output, hence RUSTC_BOOTSTRAP.
"""
import hashlib
import json
import os
import subprocess
import sys

GROUND = ["-p", "trackdrop", "--no-default-features", "--features", "ground"]
WORKSPACE = ["--workspace", "--all-targets"]


def unit_graph(selection):
    env = dict(os.environ, RUSTC_BOOTSTRAP="1")
    out = subprocess.run(
        ["cargo", "build", "--unit-graph", "-Z", "unstable-options", *selection],
        capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout)["units"]


def identities(units):
    """Each unit's identity: its package, target, mode, features and profile, and its deps'."""
    ids = {}

    def identity(i):
        if i not in ids:
            u = units[i]
            own = (u["pkg_id"], u["target"]["name"], u["mode"], sorted(u["features"]),
                   u["profile"]["opt_level"], u["profile"]["debuginfo"])
            deps = sorted(identity(d["index"]) for d in u["dependencies"])
            ids[i] = hashlib.sha1(repr((own, deps)).encode()).hexdigest()
        return ids[i]

    return [identity(i) for i in range(len(units))]


def main():
    workspace, ground = unit_graph(WORKSPACE), unit_graph(GROUND)
    built = set(identities(workspace))
    new = {i for i, h in enumerate(identities(ground)) if h not in built}
    variants = {}
    for u in workspace:
        variants.setdefault(u["pkg_id"], set()).add(", ".join(sorted(u["features"])))
    print(f"the ground build has {len(ground)} units, {len(new)} not in the workspace's build")
    for i in sorted(new, key=lambda i: ground[i]["pkg_id"]):
        u = ground[i]
        # Only a cascade's first units differ by their own features; the rest follow them.
        if not any(d["index"] in new for d in u["dependencies"]):
            name = u["pkg_id"].split("#")[-1]
            print(f"  {name} ({u['target']['name']}, {u['mode']}): "
                  f"features [{', '.join(sorted(u['features']))}]; the workspace's: "
                  + " or ".join(f"[{v}]" for v in sorted(variants.get(u["pkg_id"], []))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
