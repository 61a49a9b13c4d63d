"""Which pythonfmu an FMU is built with: FMI 2.0 (pythonfmu) or FMI 3.0 (pythonfmu3).

The same adapter (:mod:`fmus.slave`) and the same model sources are bundled into both; an FMI
3.0 build stages this file with ``FMI = 3`` (:mod:`fmus.build`), so the two builds bundle
different content, under different package names, and run side by side in one process.
"""

FMI = 2

if FMI == 3:
    from pythonfmu3 import Fmi3Causality as Causality  # noqa: F401
    from pythonfmu3 import Fmi3Slave as Slave  # noqa: F401
    from pythonfmu3 import Fmi3Variability as Variability  # noqa: F401
    from pythonfmu3.enums import Fmi3Initial as Initial  # noqa: F401
    from pythonfmu3.enums import Fmi3Status as Status  # noqa: F401
    from pythonfmu3.variables import Boolean, Dimension, String  # noqa: F401
    from pythonfmu3.variables import Float64 as Real  # noqa: F401
    from pythonfmu3.variables import Int32 as Integer  # noqa: F401
else:
    from pythonfmu import Fmi2Causality as Causality  # noqa: F401
    from pythonfmu import Fmi2Slave as Slave  # noqa: F401
    from pythonfmu import Fmi2Variability as Variability  # noqa: F401
    from pythonfmu.enums import Fmi2Initial as Initial  # noqa: F401
    from pythonfmu.enums import Fmi2Status as Status  # noqa: F401
    from pythonfmu.variables import Boolean, Integer, Real, String  # noqa: F401

    Dimension = None  # FMI 2.0 has no arrays
