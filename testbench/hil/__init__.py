"""Hardware-in-the-loop rehearsal: the plant paced to the wall clock (``hil``), a controller FMU as
its own CAN node process (``node``), the bus between them (``busspec``) and the command that
runs both (``rehearse``)."""
