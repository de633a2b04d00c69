uint8 channels       # Number of channels
uint32 sample_rate   # Sampling rate [Hz]
string sample_format # Audio format (e.g. S16LE)
uint32 bitrate       # Amount of audio data per second [bits/s]
string coding_format # Audio coding format (e.g. WAVE, MP3)
