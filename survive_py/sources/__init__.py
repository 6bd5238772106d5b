"""Capture sources: usbmon pcap, libsurvive recordings, live devices."""
