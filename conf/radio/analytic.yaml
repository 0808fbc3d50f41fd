# The analytic channel: 3GPP TR 36.777 UMa-AV path loss, LoS decided by the building map.
channel: analytic
