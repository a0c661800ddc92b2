"""The asyncio daemon (``rtdpd serve``) and its control socket."""
