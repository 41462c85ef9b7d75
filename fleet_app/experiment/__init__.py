"""The paper's experiment on this machine: the robots' network, the emulated cloud link, figures.

`link` and `nfqueue` are pure (the link's delay model, the netlink codec); `emulator` is the
delay line that holds each packet in the kernel's queue; `robotnet` makes and removes the
robots' network namespace (root needed).
"""
