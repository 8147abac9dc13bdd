# Post-processes lcm-gen's Python types (as cmake/HardenLcmDecode.cmake does the C++ headers):
# a string length below 1 (the terminating NUL is counted) is rejected, as the hardened C++
# decode() rejects it, so that both languages accept exactly the same messages. Short reads
# and negative array lengths are caught by the reader gap_stack.lcm_types passes to decode().
# Usage: cmake -DFILES="a.py;b.py" -P harden_lcm_python.cmake
foreach(f ${FILES})
  file(READ ${f} text)
  string(REGEX REPLACE
    "\n([ \t]*)(__[A-Za-z0-9_]+_len) = struct.unpack\\('>I', buf.read\\(4\\)\\)\\[0\\]"
    "\n\\1\\2 = struct.unpack('>I', buf.read(4))[0]\n\\1if \\2 < 1 or \\2 > 0x7fffffff: raise ValueError('bad string length')  # gap-stack"
    text "${text}")
  file(WRITE ${f} "${text}")
endforeach()
