"""Tools around binpose's data that binpose itself never imports: the scanner simulator
(:mod:`data_tools.simulator`), which writes dataset roots with :mod:`binpose.scans`."""
