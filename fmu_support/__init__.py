"""FMU plumbing shared by every FMU of cable-cosim: parameter specs and the slaves' helper objects.

:mod:`fmu_support.paramspec` is FMI-free (the math packages use it); :mod:`fmu_support.slave`
imports PythonFMU and is used by the FMU wrappers only.

Every FMU script defines one class that derives directly from ``Fmi2Slave``, owns one
helper object (``self.block``, a :class:`fmu_support.slave.Block`) and takes its FMI methods
from :class:`fmu_support.slave.BlockMethods`, which hands each to the block; the script itself
defines ``__init__``::

    class Pid(BlockMethods, Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.block = LawBlock(self, PidLaw)

A wrapper must define at least one function (its ``__init__``) in its own script, because of
what PythonFMU 0.7.0's C++ loader (``findClass`` in ``PySlaveInstance.cpp``, the stock binary
the build falls back to without a C compiler) does at every ``fmi2Instantiate``. The loader
imports the module named in ``resources/slavemodule.txt``, executes the script's source again
with the module's dict as globals and a fresh dict as locals, walks the ``__mro__`` of every
class in that fresh dict (matching the ``repr`` of each entry against ``<class '...Fmi2Slave'>``),
takes the class in which ``Fmi2Slave`` sits deepest, and instantiates the module's attribute of
that name. Its clean-up releases one reference to the module's dict that it does not own
(``PyModule_GetDict`` returns a borrowed reference), and it never releases the MRO lists,
so the classes created by that execution stay alive with the functions defined in their
bodies, each of which holds a reference to the dict. Each instantiation thus changes the
dict's reference count by the number of functions defined in the script's classes, minus
one. A class that defines no function of its own (all inherited from another module, or
assigned from another module's functions) loses its module dict at the first instantiation:
the second one in the same process fails ("Failed to instantiate model" in fmpy) or crashes.
A class that defines ``__init__`` in the script can be instantiated again and again. The
project's own FMI library (``fmu_support/native``) imports the module (once per process) and
takes its ``Fmi2Slave`` subclass without executing the script again. (PythonFMU's Python
builder picks the ``Fmi2Slave`` subclass with the longest MRO in the script and rejects a
tie.)
"""
