"""The station: scenario dataclasses, the plant from directives, sim drivers, cameras.

It knows neither perception nor control: MakeStation builds a diagram with <instance>.<signal> ports
that controllers and perception systems are wired to.
"""
