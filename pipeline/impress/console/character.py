"""`impress character import|mannequin`: UsdSkel character assets from glTF, or a mannequin for any skeleton."""

from __future__ import annotations

import argparse

from impress.console.options import USD_OUTPUTS, add_units, positive_float

HELP = "character assets: import a glTF character, or build a mannequin for any skeleton"
DESCRIPTION = ("import: a glTF 2.0 character (.gltf/.glb: skinned meshes, skeleton, base-colour textures, its own "
               "animations) -> a UsdSkel asset, Y up, metres, textures copied beside it and each animation as a "
               "layer that plays it. mannequin: a smooth-skinned body of capsules for the skeleton of any motion "
               "file (BVH, capture or variant layer), so a library renders as bodies without an artist's mesh.")


def configure(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION", parser_class=type(p))
    imp = sub.add_parser("import", help="a glTF character -> a UsdSkel character asset",
                         description="CHAR.gltf|.glb -> CHAR.usda|.usdc (SkelRoot > Skeleton, Meshes bound with "
                         "SkelBindingAPI, UsdPreviewSurface materials), textures/ beside it, and "
                         "CHAR.<animation>.usdc for each of the file's animations")
    imp.add_argument("input", metavar="CHAR.gltf|.glb")
    imp.add_argument("-o", "--output", required=True, metavar="CHAR.usda|.usdc",
                     help="the asset; also writes textures/CHAR_<image>.<ext> and CHAR.<animation>.usdc beside it "
                     "(replacing only files of this asset's, never a file of yours of that name)")
    imp.add_argument("--name", help="asset name: the SkelRoot prim's name (default: the output's stem)")
    imp.add_argument("--fps", type=positive_float, help="frame rate the animations are sampled at (default: their "
                     "keys' own rate)")
    imp.add_argument("--no-animations", action="store_true", help="leave the file's animations out")
    man = sub.add_parser("mannequin", help="a skinned body for the skeleton of any motion file",
                         description="SKELETON_SOURCE (BVH, capture or variant layer) -> CHAR.usda: capsules on its "
                         "bones with smooth weights, and the file's motion beside it as CHAR.<stem>.usdc")
    man.add_argument("input", metavar="SKELETON_SOURCE")
    man.add_argument("-o", "--output", required=True, metavar="CHAR.usda|.usdc",
                     help="the asset; also writes CHAR.<source stem>.usdc beside it (its motion; replacing only an "
                     "animation layer of this asset's, never a file of yours of that name)")
    man.add_argument("--name", help="asset name: the SkelRoot prim's name (default: the output's stem)")
    man.add_argument("--no-animation", action="store_true", help="write the body only, not the source's motion")
    add_units(man, "a BVH source")


def main(a: argparse.Namespace) -> int:
    from impress.outputs import OutputPlan

    plan = OutputPlan(inputs=[a.input])  # (the files written beside -o are checked as they are named)
    plan.file(a.output, "-o", USD_OUTPUTS)
    with plan.protected():
        if a.action == "import":
            from impress.usd.character import import_character

            text = import_character(a.input, a.output, fps=a.fps, name=a.name, animations=not a.no_animations)
        else:
            from impress.usd.character import write_mannequin

            text = write_mannequin(a.input, a.output, units=a.units, name=a.name, animation=not a.no_animation)
    print(text)
    return 0
