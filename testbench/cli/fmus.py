"""``testbench fmus``: the built-in FMUs, listed and built."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import BadInput
from .common import EXIT_OK


def _built(fmu: Path) -> None:
    """A built FMU's path, and on stderr what the compiler warned building it (kept with it)."""
    from .. import fmubuild

    print(fmu)
    said = fmubuild.warnings_of(fmu).rstrip()
    if said:
        print(f"testbench: {fmu}: the compiler warned:\n{said}", file=sys.stderr)


def cmd_fmus(args) -> int:
    import warnings

    from .. import fmubuild

    with warnings.catch_warnings():  # (every FMU's warnings are said by _built, a cached one's too)
        warnings.simplefilter("ignore", fmubuild.CompilerWarnings)
        return _fmus(args)


def _fmus(args) -> int:
    from .. import fmubuild

    if args.action == "list":
        for spec in fmubuild.models():
            versions = ", ".join(f"{v}.0" for v in spec.fmi_versions)
            print(
                f"{spec.name:<14} {spec.kind:<10} joints {','.join(map(str, spec.joints)):<8} FMI {versions:<8}  "
                f"{spec.description}"
            )
        return EXIT_OK
    out = Path(args.output) if args.output else None
    if args.action == "path":
        if not args.models:
            raise BadInput("fmus path: name a built-in (testbench fmus list) or a model folder")
        for model in args.models:
            print(_path_of(model, args.joints, args.fmi, out))
        return EXIT_OK
    if not args.models:
        fmubuild.build_all(out, force=args.force, progress=_built)
        return EXIT_OK
    for model in args.models:  # a built-in name, or a model folder anywhere (model.toml + model.c)
        if (fmubuild.SOURCE_DIR / model / "model.toml").is_file() and not Path(model).is_dir():
            fmubuild.build_every(fmubuild.model_spec(model), out, force=args.force, progress=_built)
        elif Path(model).is_dir():
            if out is not None:
                raise BadInput(
                    f"-o: a model folder ({model}) is built into its own corner of the build cache; "
                    f"-o is for the built-in controllers"
                )
            fmubuild.build_every(fmubuild.folder_spec(Path(model)), force=args.force, progress=_built, folder=True)
        else:
            known = ", ".join(m.name for m in fmubuild.models())
            raise BadInput(f"{model}: neither a built-in model ({known}) nor a model folder (model.toml + model.c)")
    return EXIT_OK


def _path_of(model: str, joints: int, fmi: int, out: Path | None) -> Path:
    """The FMU of a built-in or a model folder at joints and fmi, built if need be."""
    from .. import fmubuild

    if (fmubuild.SOURCE_DIR / model / "model.toml").is_file() and not Path(model).is_dir():
        return fmubuild.build(model, joints, fmi, out)
    if Path(model).is_dir():
        if out is not None:
            raise BadInput(f"-o: a model folder ({model}) is built into its own corner of the build cache")
        return fmubuild.build_folder(Path(model), joints, fmi)
    known = ", ".join(m.name for m in fmubuild.models())
    raise BadInput(f"{model}: neither a built-in model ({known}) nor a model folder (model.toml + model.c)")
