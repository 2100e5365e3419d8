"""What every FMU of cable-cosim shares: parameter specs, the slaves' helper objects, the FMI library.

The build copies these modules flat into every FMU, next to the FMU's own package.

- :mod:`fmu_support.paramspec`: parameter sets as frozen dataclasses with names, units
  and allowed ranges (FMI-free: the math packages and the master use it);
- :mod:`fmu_support.compiled`: the compiled form of a package's kernels, where it fits
  (FMI-free);
- :mod:`fmu_support.block`: :class:`~fmu_support.block.Block`, the helper object of one
  slave (its variables, their fast access, the checks, the FMU state); the only module
  that imports PythonFMU;
- :mod:`fmu_support.sampled` and :mod:`fmu_support.continuous`: the two exchange rules,
  :class:`~fmu_support.sampled.SampledBlock` (control laws, TDE buffer) and
  :class:`~fmu_support.continuous.ContinuousBlock` (plant, reference);
- :mod:`fmu_support.grid`: the communication grid recovered from an importer's clock;
- :mod:`fmu_support.fmu_state`: the FMU state as plain data and its serialized form;
- :mod:`fmu_support.slave`: :class:`~fmu_support.slave.BlockMethods`, the FMI methods of
  an FMU class, each handed to its block;
- ``native/``: the project's FMI 2.0 library in C, which runs the slaves (see its README).

An FMU script (``*_fmu.py``) subclasses one of the two exchange rules with the variables
and the model, and defines one class that derives from ``BlockMethods`` and ``Fmi2Slave``
and creates its block::

    class Pid(BlockMethods, Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.block = LawBlock(self, PidLaw)

That class must define its own ``__init__`` in the script. PythonFMU's stock FMI library
(which an FMU built without a C compiler carries) runs the script again at every
instantiation and keeps the module alive only through the functions defined in the
script's classes, so a class that defines none fails to instantiate a second time.
"""
