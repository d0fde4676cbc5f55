"""pyserial URL handlers: `serial_for_url("bs2sim://...")` finds `protocol_bs2sim` here.

`stampgen.bridge.register_url_handlers()` appends this package to
`serial.protocol_handler_packages` (pyserial's extension hook).
"""
