"""Who may say what on the bus: certificates (certs.py) and Zenoh access control (acl.py).

Without them any process that reaches the router may publish as any node (a forged
`msg/base` would be taken for the base's chain).  With mutual TLS every session proves a
name (its certificate's common name) and the router's access control lets each name put
only on its own keys.
"""
