"""Build of the optional compiled inner loop ``cfsr_gym._fastloop`` (cfsr_gym/_ext/fastloop.cpp), the
compiled primitive distances ``cfsr_gym._geometry`` (cfsr_gym/_ext/geometry.cpp, on coal's headers and
``libcoal.so`` from the ``libcoal`` wheel that ``pin`` requires) and the planner's compiled operator
arithmetic ``planners._ga`` (planners/_ext/ga.cpp).

Everything else is configured in pyproject.toml. The extension compiles against the Pinocchio and Eigen
headers of the ``pin`` and ``cmeel-eigen`` wheels (build requirements, installed by pip in the build
environment under ``site-packages/cmeel.prefix``) and links ``libpinocchio_default.so``, which the
``pinocchio`` package loads at import (``cfsr_gym.simulation`` imports it first). If the build fails
(no C++ compiler, headers missing) the package still installs and runs the Python path
(``optional=True``; ``cfsr_gym.simulation.fast_path_available()`` says which).
"""

from __future__ import annotations

import sys
from pathlib import Path

from setuptools import Extension, setup


def _cmeel_dir(*parts: str) -> Path | None:
    """First ``<sys.path entry>/cmeel.prefix/<parts>`` that exists (build env first, then the user's)."""
    for p in sys.path:
        d = Path(p, "cmeel.prefix", *parts)
        if d.exists():
            return d
    return None


def _extensions() -> list[Extension]:
    try:
        import pybind11
    except ImportError:
        print("cfsr-gym: pybind11 missing, building without the compiled inner loop", file=sys.stderr)
        return []
    pyb = pybind11.get_include()
    pin_inc = _cmeel_dir("include", "pinocchio")
    eigen_inc = _cmeel_dir("include", "eigen3", "Eigen")
    lib = _cmeel_dir("lib", "libpinocchio_default.so")
    if pin_inc is None or eigen_inc is None or lib is None:
        print(
            "cfsr-gym: Pinocchio or Eigen headers not found (build requirements pin, cmeel-eigen); "
            "building without the compiled inner loop",
            file=sys.stderr,
        )
        return _ga(pyb)
    return [*_fastloop(pyb, pin_inc, eigen_inc, lib), *_geometry(pyb, eigen_inc), *_ga(pyb)]


def _ga(pyb: str) -> list[Extension]:
    """``planners._ga``: the element arithmetic of the planner's NSGA-II operators (pybind11 only). No
    contraction of a * b + c into FMA: the results are numpy's, bit for bit."""
    return [
        Extension(
            "planners._ga",
            sources=["planners/_ext/ga.cpp"],
            include_dirs=[pyb],
            extra_compile_args=["-std=c++17", "-O2", "-g0", "-fvisibility=hidden", "-ffp-contract=off"],
            language="c++",
            optional=True,
        )
    ]


def _geometry(pyb: str, eigen_inc: Path) -> list[Extension]:
    """``cfsr_gym._geometry``: the exact distances of primitive scenes on coal (libcoal, which ``pin``
    requires; ``import coal`` loads it before the extension, as ``import pinocchio`` does for _fastloop)."""
    coal_inc = _cmeel_dir("include", "coal", "distance.h")
    lib = _cmeel_dir("lib", "libcoal.so")
    if coal_inc is None or lib is None:
        print(
            "cfsr-gym: coal headers not found (libcoal); building without compiled distances", file=sys.stderr
        )
        return []
    return [
        Extension(
            "cfsr_gym._geometry",
            sources=["cfsr_gym/_ext/geometry.cpp"],
            include_dirs=[pyb, str(coal_inc.parent.parent), str(eigen_inc.parent)],
            library_dirs=[str(lib.parent)],
            libraries=["coal"],
            define_macros=[("NDEBUG", None)],
            extra_compile_args=["-std=c++17", "-O2", "-g0", "-fvisibility=hidden"],
            language="c++",
            optional=True,
        )
    ]


def _fastloop(pyb: str, pin_inc: Path, eigen_inc: Path, lib: Path) -> list[Extension]:
    return [
        Extension(
            "cfsr_gym._fastloop",
            sources=["cfsr_gym/_ext/fastloop.cpp"],
            include_dirs=[pyb, str(pin_inc.parent), str(eigen_inc.parent)],
            library_dirs=[str(lib.parent)],
            libraries=["pinocchio_default"],
            define_macros=[
                # the compile definitions of Pinocchio's CMake target (pinocchioTargets.cmake)
                ("BOOST_MPL_LIMIT_LIST_SIZE", "30"),
                ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
                ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None),
                ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
                # use the explicit template instantiations of libpinocchio_default.so
                ("PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", None),
                ("NDEBUG", None),
            ],
            # -O2 and no debug info keep the one heavy translation unit to about a minute
            extra_compile_args=["-std=c++17", "-O2", "-g0", "-fvisibility=hidden"],
            language="c++",
            optional=True,
        )
    ]


setup(ext_modules=_extensions())
