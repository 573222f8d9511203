"""The coupling engine: who advances when, with which interface data (docs/coupling.md).

* ``coupling.py``: :class:`~coupler.schemes.coupling.Coupling`, the facade a run drives, and the tables
  scheme name -> class and accelerator name -> class;
* ``scheme.py``: the interface of a scheme; ``explicit.py``: the serial- and parallel-explicit schemes
  with the added-mass and oscillation checks; ``implicit.py``: the implicit scheme;
* ``safeguards.py``: trust region, Newton fallback, window splits, the explicit checks, as named objects;
* ``layout.py``: the interface layout, which alone knows a 2D beam from a 3D plate;
* ``accelerators.py``: the updates of the implicit iterate (Aitken, IQN-ILS, constant relaxation);
* ``handles.py``: the participants as the schemes see them, in this process or behind the hub;
* ``records.py``: the record of one window (``/coupling/windows`` in results.h5);
* ``settings.py``: the ``[coupling]`` settings, the scheme choices and the errors that stop a run.
"""
